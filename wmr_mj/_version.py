"""The version of wmr_mj, apart from the package so that its modules read it without importing
the package's interface (wmr_mj/__init__.py)."""

__version__ = "0.1.0"
