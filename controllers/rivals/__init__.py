"""Two classical rivals of AFC, written as a user would write a controller of their own: only
against the public controller contract (`reset()`, `step(obs, ref) -> (tau_r, tau_l)`, the
optional logged `estimate_r/l`), from the reduced model, and installed by name through the
entry-point group `wmr_mj.controllers` (pyproject.toml), not by any edit of the project.

- `smc`: sliding-mode control of P with a boundary layer (controllers/rivals/smc.py);
- `dob`: a disturbance-observer controller with a first-order Q-filter and an outer PD
  (controllers/rivals/dob.py).

docs/api.md, "Writing a controller: two worked examples", walks through both and their gains.
"""

from wmr_mj.controllers.rivals.dob import DisturbanceObserverController, dob
from wmr_mj.controllers.rivals.smc import SlidingModeController, smc

__all__ = ["DisturbanceObserverController", "SlidingModeController", "dob", "smc"]
