"""throwing-cgan: a reproduction of "Motion Generation Considering Situation with
Conditional Generative Adversarial Networks for Throwing Robots" (Kutsuzawa et al.).

Core modules: :mod:`throwing.spec` (the task), :mod:`throwing.primitives`,
:mod:`throwing.kinematics`, :mod:`throwing.analytic` (the paper's contact rule).
"""

import os

# Off-screen rendering needs the GL backend chosen before mujoco is first imported;
# OSMesa works everywhere (set MUJOCO_GL=egl to use a GPU's EGL instead).
os.environ.setdefault("MUJOCO_GL", "osmesa")

from .spec import DEFAULT_SPEC, TaskSpec  # noqa: E402

__version__ = "0.1.0"
__all__ = ["DEFAULT_SPEC", "TaskSpec", "__version__"]
