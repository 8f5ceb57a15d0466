"""A process that warms the compiled kernels up and flies them as the service does, and the
JIT cache such a process builds from cold (shared by the cache's and the install's tests)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

EXERCISE = """
import json, numpy as np
from guidance import compiled
from guidance import compiled
from guidance.aim import Plane, choose_aim_point
from guidance.engagement import law_state
from guidance.limits import VehicleLimits, limit_acceleration, limit_velocity, shape_command
from guidance.limits import track_velocity
from guidance.paper import paper_2d
from guidance.synthesis import SynthesisConfig, synthesize
from companion.evaluation.closed_loop import fly

first = compiled.warm_up()
before = [len(k.signatures) for k in compiled.KERNELS]
# The entry points again, with the inputs other callers give: ints, lists, other limits.
lim = VehicleLimits(max_load_factor_g=1, max_speed_m_s=20, min_speed_m_s=2)
own_v = [10, 0, 0]
rel, vel = np.array([[150, 3, 0], [400, -40, 5]]), np.array([[-8, 0, 0], [0, 5, 0]])
aim = choose_aim_point(own_v, rel, vel, [15, 10], [True, False], lim, margin_m=5.0).aim
for tau in (0, 0.5):
    synthesize(aim, [1, 2, 3], own_v, rel, vel, 15, lim, SynthesisConfig(time_constant_s=tau))
law_state(aim, np.array([3, 4]), 0, 1, 2, [0, 0, 0], rel[0], vel[0])
limit_velocity([[1, 2, 3]], lim)
limit_acceleration([1, 2, 3], np.zeros((2, 3)), lim)
track_velocity(own_v, [0, 10, 0], 1, lim)
shape_command(np.array(own_v), np.array(own_v), lim, 0)
fly(paper_2d())
# The service's core through an encounter, from the first report of a newcomer to the hand-back
# (its arrays are views, broadcasts and slices: a read-only one is another signature).
from tests.corefaults import head_on
head_on().run(40.0)
after = [len(k.signatures) for k in compiled.KERNELS]
print(json.dumps({"first": [first.loaded, first.compiled], "again": compiled.warm_up().compiled,
                  "before": before, "after": after}))
"""


def run_exercise(cache_dir: Path | None) -> dict:
    """Run EXERCISE in a fresh process with its JIT cache in ``cache_dir`` (None: the
    environment's); its counts."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    proc = subprocess.run(
        [sys.executable, "-c", EXERCISE], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def build_cold_cache(path: Path) -> Path:
    """A JIT cache in ``path`` built by a cold process, its counts kept beside it
    (``cold.json``)."""
    (path / "cold.json").write_text(json.dumps(run_exercise(path)))
    return path
