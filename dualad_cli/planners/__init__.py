"""Bottom-layer motion planners, each registered by plain name in ``base``.

Importing this package imports every planner module so that the registry is complete.
"""

from dualad_cli.planners import log_replay, idm, lattice_idm  # noqa: F401
from dualad_cli.planners import frenetix, pdm_closed  # noqa: F401
