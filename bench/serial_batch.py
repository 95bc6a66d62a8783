"""The serial side of bench/run.py's parallel figure: a matrix run one run after another in a
fresh process, as `wmr-mj paper --jobs 1` runs its batch.

    python bench/serial_batch.py SPEC.json RESULT.json

SPEC holds `paper_matrix`'s arguments and the output folder. The process first does what the
command does before its batch (its own imports, the matrix), untimed; then the engine's serial
batch is timed from its call to its return. So the serial figure pays what the serial command
pays, once: the lazy imports and numba's kernel loads of its first runs. Measured in the
benchmark's own process instead, the serial side would run warm from the figures before it,
against pool workers that start cold. RESULT gets the batch's wall time and its per-run spans.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(spec_path: str, result_path: str) -> None:
    spec = json.loads(Path(spec_path).read_text())
    import wmr_mj.cli  # noqa: F401  (the command's own imports, before its batch)
    from wmr_mj.batch import paper_matrix
    from wmr_mj.engine import Job, Serial, Stats, execute
    from wmr_mj.scenario import label

    scenarios = paper_matrix(spec["duration"], **spec["matrix"])
    jobs = [Job(label(sc), sc) for sc in scenarios]
    stats = Stats()
    t0 = time.perf_counter()
    execute(jobs, spec["out"], Serial(), stats=stats)
    wall = time.perf_counter() - t0
    Path(result_path).write_text(json.dumps({"wall_s": wall, "names": [j.name for j in jobs],
                                             "spans": stats.spans}))


if __name__ == "__main__":
    main(*sys.argv[1:3])
