"""cellpuncture: autonomous positioning of a piezo-actuated cell puncture mechanism.

SI units everywhere inside the package (m, s, V, N); micrometres and
millinewtons appear only at the edges (CLI, reports, files), always labelled.
"""

from ._numba_cache import configure_numba_cache as _configure_numba_cache

__version__ = "0.1.0"

_configure_numba_cache(__version__)
