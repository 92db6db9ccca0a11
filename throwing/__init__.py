"""throwing-cgan: a reproduction of "Motion Generation Considering Situation with
Conditional Generative Adversarial Networks for Throwing Robots" (Kutsuzawa et al.).

Core modules: :mod:`throwing.spec` (the task), :mod:`throwing.primitives`,
:mod:`throwing.kinematics`, :mod:`throwing.analytic` (the paper's contact rule).
"""

from .spec import DEFAULT_SPEC, TaskSpec

__version__ = "0.1.0"
__all__ = ["DEFAULT_SPEC", "TaskSpec", "__version__"]
