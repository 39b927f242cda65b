"""The thermal effects' physics: materials per land-cover class (:mod:`.materials`), layered conduction
(:mod:`.conduction`), each face's surface energy balance through one time step (:mod:`.balance`), the
first surface along a ray (:mod:`.raytrace`), the view factors between surfaces (:mod:`.exchange`) and
the time-ordered march (:mod:`.march`)."""
