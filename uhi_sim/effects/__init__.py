"""Physical effects, one module each, chosen by name; a run computes only the effects it asks for.

========================  ==============================================================  =========
effect                    what it adds                                                    module
========================  ==============================================================  =========
``direct``                sun hours and direct (beam) irradiation, trees opaque           direct
``transmission``          the share of the beam (and of the sky) that passes canopy       transmission
``sky``                   sky view factor and isotropic diffuse irradiation (SVF x DHI)   sky
``global``                global irradiation = direct + diffuse                            global_irradiation
``reflected``             shortwave reflected onto each face by the surfaces it sees       surface
``longwave``              longwave from the sky, the canopy and every surface it sees      surface
``surface_temperature``   each DSM face's energy balance and temperature through time      surface
``tmrt``                  a standing person's mean radiant temperature at output.height    person
``utci``                  the Universal Thermal Climate Index from Ta, RH, wind and Tmrt   person
========================  ==============================================================  =========

The thermal effects (:mod:`uhi_sim.heat`, the physics in :mod:`uhi_sim.thermal`; a person's
radiation and UTCI in :mod:`uhi_sim.thermal.person`) are computed together in one time-ordered march
per configuration; they need a weather file with air temperature and humidity (``irradiance.model:
weather``). ``tmrt`` needs the surfaces' temperatures (the march), ``utci`` needs ``tmrt``.

Effects are turned on by the config key ``effects`` (default ``[direct]``) and by the variables asked
for in ``output.variables``; :func:`resolve` closes the set over what each effect needs.
:mod:`uhi_sim.plan` then decides the renders.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

#: every effect, in the order a plan lists them
EFFECTS: tuple[str, ...] = ("direct", "transmission", "sky", "global", "reflected", "longwave", "surface_temperature",
                             "tmrt", "utci")

#: the effects of the thermal march (:mod:`uhi_sim.heat`): they need air temperature and humidity
THERMAL: frozenset[str] = frozenset({"reflected", "longwave", "surface_temperature", "tmrt", "utci"})

#: the effects at a person's height (:mod:`uhi_sim.thermal.person`): per ground cell, not per face
PERSON: frozenset[str] = frozenset({"tmrt", "utci"})

#: effect -> the per-cell variables it writes (units and CF names in :data:`uhi_sim.output.VARIABLES`)
EFFECT_VARIABLES: dict[str, tuple[str, ...]] = {
    "direct": ("sun_hours", "direct_irradiation", "hot_hours_shaded"),  # = uhi_sim.effects.direct.VARIABLES
    "transmission": ("transmitted_irradiation",),
    "sky": ("sky_view_factor", "diffuse_irradiation"),
    "global": ("global_irradiation",),
    "reflected": ("reflected_irradiation",),
    "longwave": ("longwave_in_mean", "longwave_out_mean"),
    "surface_temperature": ("surface_temperature_mean", "surface_temperature_max"),
    "tmrt": ("tmrt_mean", "tmrt_max"),
    "utci": ("utci_mean", "utci_max", "heat_stress_hours"),
}

#: the variables written per ground cell at a person's height (not per face; NaN off the ground)
PERSON_VARIABLES: frozenset[str] = frozenset(EFFECT_VARIABLES["tmrt"] + EFFECT_VARIABLES["utci"])

#: variable -> effects it needs (the transmitted beam needs the beam)
VARIABLE_NEEDS: dict[str, tuple[str, ...]] = {
    **{v: (e,) for e, vs in EFFECT_VARIABLES.items() for v in vs},
    "transmitted_irradiation": ("transmission", "direct"),
}

#: effect -> effects it needs
REQUIRES: dict[str, tuple[str, ...]] = {
    "direct": (), "transmission": (), "sky": (), "global": ("direct", "sky"),
    # a face's reflected light is what the faces it sees receive from the sun and the sky
    "reflected": ("direct", "sky"),
    # emission at each surface's own temperature, and the temperature from the full budget
    "longwave": ("surface_temperature",),
    "surface_temperature": ("direct", "sky", "reflected", "longwave"),
    # a person receives what the surfaces at their temperatures send; UTCI needs the person's Tmrt
    "tmrt": ("surface_temperature",),
    "utci": ("tmrt",),
}


@dataclass(frozen=True)
class EffectSet:
    """The effects a run computes and the variables it writes.

    Attributes
    ----------
    effects : frozenset of str
        Names from :data:`EFFECTS`, closed over :data:`REQUIRES`.
    variables : tuple of str
        Per-cell variables written, in a fixed order.
    asked : tuple of str
        What the config asked for (``effects`` plus what ``output.variables`` implies).
    """

    effects: frozenset[str]
    variables: tuple[str, ...]
    asked: tuple[str, ...]

    def __contains__(self, name: str) -> bool:
        return name in self.effects

    @property
    def ordered(self) -> tuple[str, ...]:
        return tuple(e for e in EFFECTS if e in self.effects)


def resolve(effects: Sequence[str], variables: Sequence[str] | None = None) -> EffectSet:
    """The effects a run computes and the variables it writes.

    Parameters
    ----------
    effects : sequence of str
        The effects asked for (config key ``effects``), names from :data:`EFFECTS`.
    variables : sequence of str, optional
        Only these variables are written (config key ``output.variables``), and the effects they
        need are computed; default: every variable of every effect computed.

    ``transmission`` changes the beam and the sky; asked for alone it implies ``direct``.
    """
    asked = list(dict.fromkeys(effects))
    wanted = variables
    for v in wanted or ():
        for e in VARIABLE_NEEDS[v]:
            if e not in asked:
                asked.append(e)
    todo = set(asked)
    if "transmission" in todo and not todo & {"direct", "sky", "global"}:
        todo.add("direct")
    changed = True
    while changed:
        changed = False
        for e in list(todo):
            for r in REQUIRES[e]:
                if r not in todo:
                    todo.add(r)
                    changed = True
    effects = frozenset(todo)
    computed = [v for e in EFFECTS for v in EFFECT_VARIABLES[e] if set(VARIABLE_NEEDS[v]) <= effects]
    variables = tuple(v for v in computed if not wanted or v in wanted)
    return EffectSet(effects, variables, tuple(e for e in EFFECTS if e in asked))
