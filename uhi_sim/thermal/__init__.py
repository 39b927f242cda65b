"""Surface temperatures: materials per land-cover class (:mod:`.materials`), layered conduction
(:mod:`.conduction`) and each face's surface energy balance through one time step (:mod:`.balance`)."""
