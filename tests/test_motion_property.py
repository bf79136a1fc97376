"""Random host behaviour in simulated time (rtctl.experiments.host_random): whatever a host sends,
the platform follows it and never faults. Each episode is a host drawn from a seed (steps and
teleports anywhere in the envelope and beyond it, smooth motion, pauses shorter than the stream
timeout, 30–1000 Hz, jitter, dropped and reordered datagrams) played through the real datagram
receiver into the executive on the simulated rig. Properties, every cycle: no fault; every commanded
and true leg inside its stroke and the leg velocity and acceleration limits; every target held for
2 s reached within 1 mm / 0.05° (the reachable pose nearest to it along the path when it lies
outside the envelope). ``rtctl bench motion --property-s`` runs longer."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

from rtctl import config
from rtctl.experiments.host_random import run_episode

#: Simulated motion per CI run: EPISODES × EPISODE_S = 10 minutes.
EPISODES = 6
EPISODE_S = 100.0


def test_random_host_behaviour_is_followed_never_faulted() -> None:
    # the episodes are independent: two processes (the machine's two cores)
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("fork")) as pool:
        results = list(pool.map(run_episode, range(1, EPISODES + 1), [EPISODE_S] * EPISODES))
    cfg = config.load_dict({})
    g, sf = cfg.geometry, cfg.safety
    for r in results:
        print(f"seed {r.seed}: {r.as_dict()}")
    for r in results:
        assert not r.faults, (r.seed, r.faults)
        assert g.length_min_m <= r.cmd_leg_min_m and r.cmd_leg_max_m <= g.length_max_m, r.as_dict()
        assert g.length_min_m <= r.true_leg_min_m and r.true_leg_max_m <= g.length_max_m, r.as_dict()
        assert r.cmd_v_max_mps <= sf.leg_velocity_max_mps * (1 + 1e-9), (r.seed, r.cmd_v_max_mps)
        assert r.cmd_a_max_mps2 <= sf.leg_acceleration_max_mps2 * (1 + 1e-6), (r.seed, r.cmd_a_max_mps2)
        assert r.true_v_max_mps <= sf.leg_velocity_max_mps, (r.seed, r.true_v_max_mps)
        assert r.true_a_max_mps2 <= sf.leg_acceleration_max_mps2, (r.seed, r.true_a_max_mps2)
        assert r.checked_holds >= 5 and not r.misses, (r.seed, r.misses)
        assert not r.edge_errors, (r.seed, r.edge_errors)
        # the episode did what it is for: teleports, pauses, dropped and reordered datagrams
        c = r.counts
        assert c["teleports"] > 0 and c["pauses"] > 0 and c["out_of_order"] > 0 and c["dropped"] > 0, (r.seed, c)
    assert sum(r.limited_holds for r in results) > 0, "no held target lay outside the envelope"
    assert sum(r.duration_s for r in results) >= 600.0
