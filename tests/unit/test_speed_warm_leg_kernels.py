"""``geometry.warm_leg_kernels`` compiles the leg tests' kernels (the zones' ``*_prisms``
queries, ``samples_below``, ``wind_leg_bounds``, ``tube_leg_margins``) with the signatures a
replan uses: with the planner worker's ``_warm`` before it, every kernel is compiled, and
neither the costs (``test_planner_warm``'s) nor a replan of ``small`` adds a signature. (The
worker's ``_warm`` in ``daemon/planner_pool.py`` is to call it: ``test_planner_warm`` holds
``_warm`` alone to the same.)"""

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
from gcs_planner.planning.geometry import warm_leg_kernels
_warm()
warm_leg_kernels()
after_warm = compiled()
from test_speed_kernels import costs
rng = np.random.default_rng(1)
for kind in ("buildings", "wind", "zone", "tube", "line", "line-tube"):
    c = costs(kind)
    c.evaluate(rng.random((7, c.encoding.dim)))
    c.evaluate(rng.random(c.encoding.dim))
import scenarios
from gcs_planner.mission.loader import load_mission
from gcs_planner.planning import emergency
from gcs_planner.planning.planner import plan
m = load_mission("small")
zone, at_s = scenarios.popup_zone(m)
p0 = plan(m, np.random.default_rng(1))
emergency.replan(m, p0, scenarios.popup_states(p0, at_s), zone, np.random.default_rng(2))
print(after_warm)
print(compiled())
"""


def test_warm_leg_kernels_compiles_what_a_replan_uses(tmp_path: Path) -> None:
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
    after_warm, after_replan = (eval(line) for line in r.stdout.split("\n")[:2])  # noqa: S307
    missing = [k for k, v in after_warm.items() if v == 0]
    assert not missing, f"left cold: {missing}"
    assert after_replan == after_warm  # no new signature, so no compile, in a real replan
