"""The compiled loop's cache folder follows every source a built-in body compiles, not only the
body's own file; a body holding a kernel from elsewhere is not cached at all."""

import math
from pathlib import Path

import numpy as np

from wmr_mj import kernel_cache


def test_every_module_the_built_in_kernels_come_from_keys_the_cache():
    import wmr_mj.controllers.rivals  # noqa: F401  (their kernels, marked jitable)
    import wmr_mj.controllers.tracking  # noqa: F401
    import wmr_mj.plants.analytic  # noqa: F401
    import wmr_mj.plants.mujoco_plant  # noqa: F401
    import wmr_mj.sensors  # noqa: F401
    from wmr_mj.build import build
    from wmr_mj.compiled_loop import compile_loop
    from wmr_mj.jitable import marked
    from wmr_mj.scenario import resolve

    ours = [f for f in marked() if "tests" not in Path(f.__code__.co_filename).parts]
    assert len(ours) > 10
    assert {Path(f.__code__.co_filename).resolve() for f in ours} <= set(kernel_cache.SOURCES)
    parts = build(resolve(overrides={"plant": "analytic", "duration": 0.01}))
    steps = compile_loop(parts.plant, parts.controller, parts.sensors, parts.ref, parts.dist,
                         np.zeros((parts.n, 16)), math.inf)
    assert Path(steps.fn._cache._cache_path).parent.name.startswith("kernels-")


def test_an_edit_to_one_source_changes_the_folder(tmp_path, monkeypatch):
    copies = []
    for i, src in enumerate(kernel_cache.SOURCES):
        dst = tmp_path / f"{i}_{src.name}"
        dst.write_bytes(src.read_bytes())
        copies.append(dst)
    monkeypatch.setattr(kernel_cache, "SOURCES", tuple(copies))
    before = kernel_cache.source_key("v")
    assert kernel_cache.source_key("v") == before
    tracking = next(p for p in copies if p.name.endswith("tracking.py"))
    tracking.write_bytes(tracking.read_bytes() + b"\n# an edit\n")
    assert kernel_cache.source_key("v") != before
    assert kernel_cache.source_key("w") != kernel_cache.source_key("v")
