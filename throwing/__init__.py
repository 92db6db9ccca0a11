"""throwing-cgan: a reproduction of "Motion Generation Considering Situation with
Conditional Generative Adversarial Networks for Throwing Robots" (Kutsuzawa et al.).

Core modules: :mod:`throwing.spec` (the task), :mod:`throwing.primitives`,
:mod:`throwing.kinematics`, :mod:`throwing.analytic` (the paper's contact rule).
"""

import os

# Off-screen rendering needs the GL backend chosen before mujoco is first imported;
# OSMesa works everywhere (set MUJOCO_GL=egl to use a GPU's EGL instead).
#: Whether MUJOCO_GL was this package's choice (not the user's): a command that never renders may
#: then turn MuJoCo's OpenGL off and skip loading it (app.cli; 0.3 s of a cold command).
GL_DEFAULTED = "MUJOCO_GL" not in os.environ
os.environ.setdefault("MUJOCO_GL", "osmesa")

from .spec import DEFAULT_SPEC, TaskSpec  # noqa: E402

__version__ = "0.1.0"
__all__ = ["DEFAULT_SPEC", "TaskSpec", "__version__"]
