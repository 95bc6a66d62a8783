"""The MJCF robot models, installed as package data of `wmr_mj.models` (pyproject.toml maps this
folder there) and read through importlib.resources by wmr_mj/model.py."""
