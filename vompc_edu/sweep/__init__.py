"""Parameter sweeps and seeded Monte Carlo studies, run as tasks on Dask."""

from .spec import *  # noqa: F403
from .spec import CONNECT_TIMEOUT, _normalise, __all__  # noqa: F401
