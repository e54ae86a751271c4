"""State estimation: the robust exact differentiator and fractional-order operators."""

from .fractional import FractionalOperator, gl_derivative, gl_weights  # noqa: F401
from .red import RobustExactDifferentiator, red_gains  # noqa: F401
