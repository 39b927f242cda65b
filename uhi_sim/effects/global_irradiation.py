"""Effect ``global``: global irradiation = direct (beam, with what passes canopy) + diffuse (sky).

Per m2 of each face's own surface [Wh m-2]; no ground-reflected component.
"""

from __future__ import annotations

import numpy as np

NAME = "global"


def variables(direct: np.ndarray, diffuse: np.ndarray) -> dict[str, np.ndarray]:
    """Per-face ``global_irradiation`` [Wh m-2] from direct and diffuse irradiation [Wh m-2]."""
    return {"global_irradiation": direct + diffuse}
