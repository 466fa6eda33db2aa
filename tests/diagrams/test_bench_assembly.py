"""bench assembly: the callback timers cover the simulation loop and leave the systems as they were."""

import importlib

from eyehand.diagrams.bench.assembly import _CALLBACKS, KINDS, CallbackTimer, measure


def test_timer_wraps_every_callback_and_restores_it():
    originals = {(m, c, n): getattr(importlib.import_module(m), c).__dict__[n] for _, m, c, n in _CALLBACKS}
    with CallbackTimer():
        for (m, c, n), method in originals.items():
            assert getattr(importlib.import_module(m), c).__dict__[n] is not method
    for (m, c, n), method in originals.items():
        assert getattr(importlib.import_module(m), c).__dict__[n] is method


def test_kinds_add_up_to_the_loop_wall_time():
    # 0.2 s of seed 001's loop: four captures after the initial one, each rendering two images. The timers must
    # count the loop only (the initialisation's capture is outside the report's wall time), so the kinds add
    # up to at most the loop's wall time; 1 ms of slack for the timers' own clock reads.
    row = measure("seed001-pbvs", ["t_max=0.2"], profile=False)
    per = row["wall_s_per_sim_s"]
    assert set(per) == set(KINDS)
    assert per["render"] > 0 and per["vision"] > 0 and per["control"] > 0
    assert sum(per[k] for k in KINDS[:3]) * row["sim_time_s"] <= row["wall_time_s"] + 1e-3
    assert row["cpu_real_time_factor"] > 0 and row["sim_time_s"] >= 0.2 - 1e-9
