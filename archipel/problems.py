"""Problems from elsewhere, for :func:`archipel.solve` and :func:`archipel.run`: any pymoo
Problem (:func:`from_pymoo`) or a plain function of one decision vector
(:func:`from_function`)."""

from archipel.shared.problems.adapters import from_function, from_pymoo

__all__ = ["from_function", "from_pymoo"]
