"""``safedec bench --safenav``: the split covers the episode and measures the eval's own episodes (the same
ones with and without the transition cache, which then runs no physics for what it replays)."""

from safedec_env.nav import speed


def test_the_split_adds_up_and_the_cache_replays_the_same_episodes():
    off = speed.episode_split(episodes=1, modes=("unconstrained", "hcd"), transitions=False)
    on = speed.episode_split(episodes=1, modes=("unconstrained", "hcd"), transitions=True)
    for r in (off, on):
        parts = r["reset"] + r["step"] + r["policy"] + r["shield"]
        assert abs(parts - r["total"]) < 1e-9 and min(r["reset"], r["step"], r["policy"]) > 0
        assert r["episodes"] == 8 and "x physics" in speed.split_table(r)
    assert off["mean_length"] == on["mean_length"]
    assert off["replayed"] == 0 and on["replayed"] > 0.3
    assert on["physics_steps"] < off["physics_steps"] * (1 - on["replayed"]) + 1e-9 + 40
