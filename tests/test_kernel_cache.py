"""The compiled kernels' cache folder follows every source they compile, not only kernels.py."""

from pathlib import Path

import numba

from wmr_mj import kernel_cache


def test_every_module_the_kernels_compile_keys_the_cache():
    import wmr_mj.kernels as kernels

    jitted = [f for f in vars(kernels).values()
              if isinstance(f, numba.core.registry.CPUDispatcher)]
    compiled_from = {Path(f.py_func.__code__.co_filename).resolve() for f in jitted}
    assert len(jitted) > 5
    assert compiled_from <= set(kernel_cache.SOURCES)
    cache = Path(kernels._cascade._cache._cache_path)
    assert cache.parent.name.startswith("kernels-")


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
