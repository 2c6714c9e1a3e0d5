"""The checkpoint segments of the scan over records (`jaxhoist.checkpoints`)."""


def test_segment_plan_is_constant_time_and_bounded():
    import time

    from jaxhoist.checkpoints import segment_plan

    for n in (1, 2, 3, 7, 97, 10007, 2**31 - 1, 10**15 + 37):  # primes included
        seg, segments = segment_plan(n)
        assert seg * (segments - 1) < n <= seg * segments  # padding of the last: < seg records
        assert seg == 1 or (seg - 1) ** 2 < n <= seg**2  # ceil(sqrt(n)): O(sqrt n) stored states
    t0 = time.perf_counter()
    segment_plan(10**18 + 9)
    assert time.perf_counter() - t0 < 0.01  # no trial division


def test_checkpoint_plan_follows_the_mode_and_the_budget():
    from jaxhoist.checkpoints import RECORD_CHECKPOINT_BYTES, checkpoint_plan, segment_plan

    n, state = 11200, 1584  # a full descent at record_every = 10, n = 5: 17.7 MB of states
    assert checkpoint_plan("records", n, state, batched=True) == (n, 1)
    assert checkpoint_plan("segments", n, state, batched=False) == segment_plan(n) == (106, 106)
    assert checkpoint_plan("auto", n, state, batched=False) == (n, 1)
    assert checkpoint_plan("auto", n, state, batched=True) == segment_plan(n)  # a sweep, a chunk
    fits = RECORD_CHECKPOINT_BYTES // state
    assert checkpoint_plan("auto", fits, state, batched=False) == (fits, 1)
    assert checkpoint_plan("auto", fits + 1, state, batched=False) == segment_plan(fits + 1)
