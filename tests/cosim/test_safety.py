"""The safety monitor checks separation between samples too (RELIABILITY "Safety claims carry
numbers"): the closest approach over each step with linear interpolation, checked against a
brute-force dense sampling (hypothesis, derandomized by tests/conftest.py), plus the counting
rules of :class:`cosim.world.safety.SafetyMonitor`."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.world.safety import SafetyMonitor, _closest_distance, overlap_in_step

S = np.linspace(0.0, 1.0, 20_001)  # dense sampling of the step


def brute_overlap(d0: np.ndarray, d1: np.ndarray, radius: float, height: float) -> bool | None:
    """Whether some s in [0, 1] has |horizontal| < radius and |vertical| < height, by dense
    sampling; None when the sampling cannot decide (the pair grazes the boundary).

    f(s) = max(|h(s)| / radius, |v(s)| / height) is Lipschitz with L = max(|Δh| / radius,
    |Δv| / height), so its true minimum lies within L·Δs/2 below the sampled minimum."""
    p = d0[None] + S[:, None] * (d1 - d0)[None]
    f = np.maximum(np.hypot(p[:, 0], p[:, 1]) / radius, np.abs(p[:, 2]) / height)
    e = d1 - d0
    lipschitz = max(np.hypot(e[0], e[1]) / radius, abs(e[2]) / height)
    low = f.min() - lipschitz * (S[1] - S[0]) / 2
    if f.min() < 1 - 1e-6:  # margin: a motion below ~3e-8 m per step counts as still
        return True
    if low > 1 + 1e-6:
        return False
    return None


coordinate = st.floats(-60, 60, allow_nan=False, allow_infinity=False)
vector = st.tuples(coordinate, coordinate, coordinate).map(np.array)


@st.composite
def motions(draw) -> tuple[np.ndarray, np.ndarray]:
    """A relative motion d0 -> d1 over a step: general, stationary, purely horizontal, purely
    vertical or parallel to an axis."""
    d0 = draw(vector)
    kind = draw(st.sampled_from(["general", "still", "horizontal", "vertical", "tiny"]))
    if kind == "still":
        return d0, d0.copy()
    d1 = draw(vector)
    if kind == "horizontal":
        d1[2] = d0[2]
    elif kind == "vertical":
        d1[:2] = d0[:2]
    elif kind == "tiny":
        d1 = d0 + (d1 - d0) * 1e-9
    return d0, d1


@settings(max_examples=300)
@given(st.lists(motions(), min_size=1, max_size=8), st.floats(0.5, 20), st.floats(0.5, 30))
def test_overlap_matches_dense_sampling(pairs, radius, height):
    d0 = np.array([p[0] for p in pairs])
    d1 = np.array([p[1] for p in pairs])
    got = overlap_in_step(d0, d1, radius, height)  # all pairs at once: rows do not interfere
    assert got.shape == (len(pairs),) and got.dtype == bool
    for m in range(len(pairs)):
        expected = brute_overlap(d0[m], d1[m], radius, height)
        if expected is not None:
            assert got[m] == expected, (d0[m], d1[m], radius, height)


@given(st.lists(motions(), min_size=1, max_size=8))
def test_closest_distance_matches_dense_sampling(pairs):
    d0 = np.array([p[0] for p in pairs])
    d1 = np.array([p[1] for p in pairs])
    got = _closest_distance(d0, d1)
    for m in range(len(pairs)):
        p = d0[m][None] + S[:, None] * (d1[m] - d0[m])[None]
        sampled = np.linalg.norm(p, axis=1).min()
        step = np.linalg.norm(d1[m] - d0[m]) * (S[1] - S[0]) / 2
        # below |Δd| = 3e-8 m a pair counts as still (its distance at s = 0 is taken)
        assert sampled - step - 1e-6 <= got[m] <= sampled + 1e-6


def _one(d0, d1, radius=10.0, height=10.0) -> bool:
    return bool(overlap_in_step(np.array([d0], float), np.array([d1], float), radius, height)[0])


def test_crossing_between_samples_is_a_collision():
    # apart at both communication points (20 m), 0.5 m apart half-way through the step
    assert _one([-20, 0.5, 0], [20, 0.5, 0])
    assert _closest_distance(np.array([[-20, 0.5, 0.0]]), np.array([[20, 0.5, 0.0]]))[
        0
    ] == pytest.approx(0.5)
    # falling through each other vertically: 30 m above, then 30 m below
    assert _one([1, 0, 30], [1, 0, -30])


def test_horizontal_and_vertical_overlap_must_be_simultaneous():
    # horizontally close for s in (0.25, 0.75), vertically close for s in (5/6, 1]
    assert not _one([-20, 0, 60], [20, 0, 0])
    # with the vertical window moved into the horizontal one, it collides
    assert _one([-20, 0, 20], [20, 0, -40])


@pytest.mark.parametrize(
    ("d0", "d1", "expected"),
    [
        ([15, 0, 0], [15, 0, 0], False),  # parallel motion (constant offset), apart
        ([5, 0, 3], [5, 0, 3], True),  # parallel motion, in contact
        ([0, 8, 12], [0, 8, 12], False),  # stationary: horizontally close, vertically apart
        ([11, 0, 0], [30, 0, 0], False),  # diverging from just outside
        ([9, 0, 0], [30, 0, 0], True),  # diverging from inside (contact at s = 0)
        ([30, 0, 0], [11, 0, 0], False),  # converging, stops just outside
        ([30, 0, 0], [9.99, 0, 0], True),  # converging, touches at the end of the step
        ([-20, 10.5, 0], [20, 10.5, 0], False),  # passes 10.5 m apart: near, no collision
        ([20, 20, 0], [-20, -20, 0], True),  # head-on through the centre
    ],
)
def test_simple_motions(d0, d1, expected):
    assert _one(d0, d1) == expected


def _monitor(n=2, radius=5.0, height=10.0, near=5.0) -> SafetyMonitor:
    return SafetyMonitor(n, body_radius_m=radius, body_height_m=height, near_miss_m=near)


def test_two_landed_agents_three_metres_apart_collide():
    m = _monitor()
    landed = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])  # Δz = 0: the original code missed it
    new = m.observe(1_000_000_000, landed, landed)
    assert [(e.kind, e.i, e.j) for e in new] == [("collision", 0, 1)]
    assert m.collisions == 1 and m.near_misses == 0
    assert m.min_separation_m == pytest.approx(3.0)


def _walk(m: SafetyMonitor, offsets: list[list[float]]) -> list[tuple[int, str]]:
    """Agent 1 at the given offsets from agent 0 (at 500 m, still) step after step."""
    base = np.array([0.0, 0.0, 500.0])
    events = []
    for k in range(1, len(offsets)):
        before = np.array([base, base + offsets[k - 1]])
        after = np.array([base, base + offsets[k]])
        events += [(k, e.kind) for e in m.observe(k * 1_000_000_000, before, after)]
    return events


def test_contact_over_several_steps_counts_once():
    m = _monitor()
    path = [[40, 0, 0], [5, 0, 0], [4, 0, 0], [3, 0, 0], [4, 0, 0], [6, 0, 0], [40, 0, 0]]
    assert _walk(m, path) == [(1, "collision")]
    assert m.collisions == 1 and m.near_misses == 0


def test_leaving_a_contact_through_the_near_band_is_not_a_near_miss():
    m = _monitor()  # collision below 10 m horizontally, near miss below 15 m
    path = [[40, 0, 0], [5, 0, 0], [12, 0, 0], [13, 0, 0], [40, 0, 0]]
    assert _walk(m, path) == [(1, "collision")]
    assert m.collisions == 1 and m.near_misses == 0


def test_separate_contacts_count_separately():
    m = _monitor()
    # out of contact over the whole of step 3 (a step that starts or ends in contact is in it)
    path = [[40, 0, 0], [5, 0, 0], [40, 0, 0], [40, 0, 0], [5, 0, 0], [40, 0, 0]]
    assert _walk(m, path) == [(1, "collision"), (4, "collision")]
    assert m.collisions == 2


def test_near_miss_only_when_not_a_collision():
    m = _monitor()
    # comes within 12 m (collision < 10 m, near miss < 15 m), stays in the band, then leaves
    path = [[-40, 12, 0], [0, 12, 0], [5, 12, 0], [60, 12, 0]]
    assert _walk(m, path) == [(1, "near_miss")]
    assert m.collisions == 0 and m.near_misses == 1
    # a step that crosses the near band into contact is one collision, no near miss
    m = _monitor()
    assert _walk(m, [[-40, 0.5, 0], [40, 0.5, 0]]) == [(1, "collision")]
    assert m.near_misses == 0
    # vertically: 12 m below with horizontal contact is a near miss (height 10 + 5)
    m = _monitor()
    assert _walk(m, [[3, 0, -12], [3, 0, -12]]) == [(1, "near_miss")]


def test_min_separation_is_the_analytic_closest_approach():
    m = _monitor(n=3)
    before = np.array([[0.0, 0, 500], [-30, 4, 503], [100, 100, 500]])
    after = np.array([[0.0, 0, 499], [30, 4, 502], [100, 100, 499]])
    m.observe(1_000_000_000, before, after)
    # pair (0, 1): relative motion (-30, 4, 3) -> (30, 4, 3): closest 5 m at mid-step
    assert m.min_separation_m == pytest.approx(5.0)
    rng = np.random.default_rng(0)
    m = _monitor(n=6)
    best = np.inf
    pos = rng.uniform(0, 80, (6, 3))
    for k in range(1, 30):
        nxt = pos + rng.normal(0, 8, (6, 3))
        m.observe(k * 1_000_000_000, pos, nxt)
        for i in range(6):
            for j in range(i + 1, 6):
                d = (pos[j] - pos[i])[None] + S[:, None] * ((nxt[j] - nxt[i]) - (pos[j] - pos[i]))
                best = min(best, np.linalg.norm(d, axis=1).min())
        pos = nxt
    assert m.min_separation_m == pytest.approx(best, abs=0.01)
    assert m.min_separation_m <= best + 1e-9


def test_single_agent_has_no_pairs():
    m = _monitor(n=1)
    assert m.observe(1, np.zeros((1, 3)), np.zeros((1, 3))) == []
    assert m.min_separation_m == np.inf
