"""The planner worker's ``_warm`` runs every compiled kernel with the signatures a real plan and a
real replan use (``geometry.warm_leg_kernels`` included: the zones' ``*_prisms`` queries,
``samples_below``, ``wind_leg_bounds``, ``tube_leg_margins``), so the first (re)plan after a
worker start neither loads nor compiles machine code.

In a fresh process with an empty numba cache (one cold compile for both claims: it is the
suite's slowest test): after ``_warm`` every kernel has a compiled signature, and neither the
real costs of both frames (the kernel tests' worlds) nor a pop-up replan of ``small`` adds one.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

_PROBE = """
import sys
sys.path.insert(0, {tests!r})
sys.path.insert(0, {bench!r})
import numpy as np
from numba.core.registry import CPUDispatcher
from gcs_planner.planning import kernels as pk
from gcs_planner.world import kernels as wk

def compiled():
    return {{
        f"{{m.__name__}}.{{n}}": len(d.signatures)
        for m in (pk, wk) for n, d in vars(m).items()
        if isinstance(d, CPUDispatcher) and d.targetoptions.get("inline") != "always"
    }}

from gcs_planner.daemon.planner_pool import _warm
assert all(v == 0 for v in compiled().values()), compiled()
_warm()
after_warm = compiled()
from test_speed_kernels import costs
rng = np.random.default_rng(1)
for kind in ("buildings", "wind", "zone", "tube", "line", "line-tube"):
    c = costs(kind)
    c.evaluate(rng.random((7, c.encoding.dim)))
    c.evaluate(rng.random(c.encoding.dim))
after_costs = compiled()
import scenarios
from gcs_planner.mission.loader import load_mission
from gcs_planner.planning import emergency
from gcs_planner.planning.planner import plan
m = load_mission("small")
zone, at_s = scenarios.popup_zone(m)
p0 = plan(m, np.random.default_rng(1))
emergency.replan(m, p0, scenarios.popup_states(p0, at_s), zone, np.random.default_rng(2))
print(after_warm)
print(after_costs)
print(compiled())
"""


def test_warm_compiles_every_kernel_a_plan_and_a_replan_use(tmp_path: Path) -> None:
    tests = str(Path(__file__).parent)
    bench = str(Path(__file__).parents[2] / "bench")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    r = subprocess.run(
        [sys.executable, "-c", _PROBE.format(tests=tests, bench=bench)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    after_warm, after_costs, after_replan = (
        eval(line)  # noqa: S307
        for line in r.stdout.split("\n")[:3]
    )
    # helpers inlined into their callers (inline="always") have no signatures of their own
    missing = [k for k, v in after_warm.items() if v == 0]
    assert not missing, f"_warm left these kernels cold: {missing}"
    assert after_costs == after_warm  # no new signature, so no compile, in the real costs
    assert after_replan == after_warm  # nor in a real replan
