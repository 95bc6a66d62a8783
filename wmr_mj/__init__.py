"""wmr-mj: a differential-drive robot with a castor on MuJoCo contact physics and on the
paper's ideal model, under PD, AFC and fuzzy PD-AFC control."""

from wmr_mj import _checkout

# Before anything imports wmr_mj.controllers: in a source checkout it is the top-level folder.
_checkout.install()

__version__ = "0.1.0"
