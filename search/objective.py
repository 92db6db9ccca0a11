"""The paper's situation objectives; the definition lives in :mod:`throwing.objective` (core), so
that the Gymnasium environments can use it too. Re-exported here for the search's callers."""

from throwing.objective import (contact_term, evaluate, kinematic_terms, landing_term,  # noqa: F401
                                penalty_terms, validity_term)

__all__ = ["evaluate", "kinematic_terms", "landing_term", "penalty_terms", "validity_term"]
