"""premover-data: the data pipeline and heads of Premover on a frozen pi0.5 backbone."""

from premover_data import numerics as _numerics

__version__ = "0.1.0"

_numerics.pin()  # before numpy, torch, numba or Mesa load: the same bytes on any x86-64 CPU (numerics.py)
