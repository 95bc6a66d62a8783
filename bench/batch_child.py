"""One side of bench/run.py's parallel figure: a matrix run through the engine in a fresh
process, as `wmr-mj paper --jobs N` runs its batch (N = 1: one run after another here; more: a
local pool of N workers).

    python bench/batch_child.py SPEC.json RESULT.json

SPEC holds `paper_matrix`'s arguments, the output folder and the number of workers. The process
first does what the command does before its batch (its own imports, the matrix), untimed; then
the batch is timed from its call to its return. So each side pays, inside the timed batch, what
the command's batch pays: the serial one its lazy imports and numba's kernel loads once, the
pool its workers' start and each worker's own first loads. Measured in the benchmark's own
process instead, both would start warm from the cases before them (and workers forked from it
would inherit all of that). RESULT gets the batch's wall time, its per-run spans and its
summary rows.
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
    from wmr_mj.batch import paper_matrix, run_batch
    from wmr_mj.engine import Pool, Serial, Stats
    from wmr_mj.scenario import label

    scenarios = paper_matrix(spec["duration"], **spec["matrix"])
    jobs = int(spec["jobs"])
    stats = Stats()
    t0 = time.perf_counter()
    rows = run_batch(scenarios, Path(spec["out"]),
                     backend=Pool(jobs) if jobs > 1 else Serial(), stats=stats)
    wall = time.perf_counter() - t0
    Path(result_path).write_text(json.dumps({
        "wall_s": wall, "names": [label(sc) for sc in scenarios], "spans": stats.spans,
        "started_at": stats.started_at, "rows": rows}))


if __name__ == "__main__":
    main(*sys.argv[1:3])
