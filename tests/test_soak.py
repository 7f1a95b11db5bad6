"""A short soak (``forearm-push bench --soak``): 20,000 env steps of random valid and invalid
actions, resets and snapshots, single and batched, and the resident memory stays flat after
a warm-up. A leak test, not a timing test."""

from __future__ import annotations

from forearm_push import bench


def test_memory_stays_flat_over_a_short_soak() -> None:
    result = bench.soak(20_000, num_envs=8, n_objects=[3, 4])
    for part in ("single", "batch"):
        r = result[part]
        assert r["steps"] == 10_000
        assert len(r["trace"]) >= 10, "RSS was sampled along the way"
        # A leak of a snapshot or a plan per step would be tens of MiB.
        assert r["growth_after_warmup_mib"] < 3.0, r
