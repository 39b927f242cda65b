"""The shader programs of the sun view: one GLSL file per stage, under ``uhi_sim/render/shaders``.

==================  =====================================================================
program             job
==================  =====================================================================
sunview             the triangle draw: face id + 1 into the index map, fragments counted
sunview_instanced   the same for instanced tree models (one per-tree placement record)
count               the visible-pixel count over the index map (``count.comp``)
probe_select        the list of faces without a fragment, and its indirect dispatch size
probe               the probe points of the listed faces against the depth buffer
==================  =====================================================================
"""

from __future__ import annotations

import re
from importlib import resources


def shader_source(name: str) -> str:
    """Text of ``uhi_sim/render/shaders/<name>``."""
    return resources.files("uhi_sim.render").joinpath("shaders", name).read_text(encoding="utf-8")


#: index-map pixels per invocation of count.comp, along a row (its ``#define RUN``)
COUNT_RUN = int(re.search(r"^#define RUN (\d+)$", shader_source("count.comp"), re.M).group(1))


def make_programs(ctx) -> dict:
    """The programs above by name (str -> moderngl.Program or ComputeShader), made in ``ctx``."""
    return {
        "sunview": ctx.program(vertex_shader=shader_source("sunview.vert"),
                               fragment_shader=shader_source("sunview.frag")),
        "sunview_instanced": ctx.program(vertex_shader=shader_source("sunview_instanced.vert"),
                                         fragment_shader=shader_source("sunview_instanced.frag")),
        "count": ctx.compute_shader(shader_source("count.comp")),
        "probe_select": ctx.compute_shader(shader_source("probe_select.comp")),
        "probe": ctx.compute_shader(shader_source("probe.comp")),
    }


def release_programs(programs: dict) -> None:
    """Release every program of :func:`make_programs`."""
    for p in programs.values():
        p.release()
