"""wmr-mj: a differential-drive robot with a castor on MuJoCo contact physics and on the
paper's ideal model, under PD, AFC and fuzzy PD-AFC control, or a controller of your own.

The Python interface (docs/api.md): `simulate` runs a scenario and returns a `Run` (status,
metrics, full-rate arrays), `compare` runs it on both plants, `load` reads a run folder back,
and `register_controller`, `register_trajectory`, `register_disturbance` and `register_inertia`
add names a scenario can use. Importing the package imports neither MuJoCo nor numpy. With
Gymnasium installed, the environment `wmr_mj/Tracking-v0` (wmr_mj/gym_env.py) is registered with
it, when gymnasium is imported (wmr_mj/gym_registration.py).
"""

from wmr_mj import _checkout

# Before anything imports wmr_mj.controllers: in a source checkout it is the top-level folder.
_checkout.install()

from wmr_mj import gym_registration  # noqa: E402
from wmr_mj._version import __version__  # noqa: E402
from wmr_mj.api import Run, compare, load, simulate  # noqa: E402
from wmr_mj.registry import (  # noqa: E402
    register_controller,
    register_disturbance,
    register_inertia,
    register_trajectory,
)

gym_registration.install()

__all__ = ["Run", "__version__", "compare", "load", "register_controller", "register_disturbance",
           "register_inertia", "register_trajectory", "simulate"]
