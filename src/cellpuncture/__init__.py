"""cellpuncture: autonomous positioning of a piezo-actuated cell puncture mechanism.

SI units everywhere inside the package (m, s, V, N); micrometres and
millinewtons appear only at the edges (CLI, reports, files), always labelled.
"""

__version__ = "0.1.0"
