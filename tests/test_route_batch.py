"""The batched route targets (``tasks.route_targets``) against the per-task path (``RouteTask.target``):
identical targets, events and task states, tick by tick; and the vectorised ``Route`` sampling.

``python tests/test_route_batch.py`` times one guidance tick of M = 1000 goto tasks both ways (not a test).
"""

import copy
import sys
import time

import numpy as np
import pytest

from swarmgnc.comms.messages import StateEstimate
from swarmgnc.mission import tasks as T
from swarmgnc.mission.route import Route

DT = 0.02


def _me(rid, p):
    return StateEstimate(rid, 0.0, tuple(float(x) for x in p), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def _random_task(rng, i):
    rid = f"r{i}"
    start_s = float(rng.choice([0.0, 0.0, rng.uniform(0, 2)]))
    kind = rng.choice(["goto", "goto", "open", "closed", "rounded", "patrol"])
    speed = float(rng.uniform(1.0, 8.0))
    if kind == "goto":
        # a few gotos to where the robot already is (a zero-length route)
        pos = np.zeros(3) if rng.random() < 0.1 else rng.normal(0, 6, 3)
        return T.GotoTask(rid, pos, speed, tolerance=float(rng.uniform(0.2, 0.6)), start_s=start_s)
    wps = rng.normal(0, 3, (int(rng.integers(2, 6)), 3))
    if rng.random() < 0.3:
        wps = np.round(wps)  # grid points: exact leg lengths
    closed = kind in ("closed", "patrol")
    tk = T.RouteTask(rid, wps, speed, closed=closed, laps=int(rng.integers(1, 4)) if closed else 1,
                     tolerance=float(rng.uniform(0.3, 1.0)),
                     corner_radius=float(rng.uniform(0.5, 3.0)) if kind in ("rounded", "patrol") else 0.0,
                     from_start=bool(rng.random() < 0.8), start_s=start_s)
    if kind == "patrol":
        tk.kind = "patrol"
    return tk


def _move(rng, p, p_tar, mode):
    """Robots that follow, lag (stand still), overtake (jump past the carrot) or jitter about the target."""
    if mode == "lag":
        return p
    if mode == "overtake":
        return p_tar + 1.5 * (p_tar - p) + rng.normal(0, 0.05, 3)
    return p + 0.6 * (p_tar - p) + rng.normal(0, 0.05, 3)


def _state(tk):
    c = tk.carrot
    return (tk.done, tk.done_t, tk.next_wp, tk.lap) + ((c.s, c.elapsed, c.v_now) if c is not None else ())


def _run_both(seed, n_tasks, n_ticks, batch_share=0.8):
    rng = np.random.default_rng(seed)
    tasks_a = [_random_task(rng, i) for i in range(n_tasks)]  # per-task path
    # and a few that surely do laps: small closed squares, one with rounded corners, robots that follow
    square = np.array([[0.0, 0, -2], [2, 0, -2], [2, 2, -2], [0, 2, -2]])
    laps = [T.RouteTask(f"lap{j}", square + j, 4.0, closed=True, laps=3, corner_radius=0.5 * j, tolerance=0.5,
                         from_start=False)
            for j in range(2)]
    # and zero-length routes: a goto to where the robot is, a one-point route not from the start
    fixed = laps + [T.GotoTask("still", np.zeros(3), 1.0),
                    T.RouteTask("point", [[1.0, 1.0, -1.0]], 1.0, from_start=False, start_s=1.0)]
    tasks_a += fixed
    n_tasks += len(fixed)
    tasks_b = copy.deepcopy(tasks_a)  # batch (mixed with per-task on some ticks and tasks)
    pos = rng.normal(0, 5, (n_tasks, 3))
    pos[-len(fixed):] = [tk.raw_waypoints[0] for tk in laps] + [np.zeros(3), [3.0, 1.0, -1.0]]
    pos[[i for i, tk in enumerate(tasks_a) if tk.kind == "goto" and not np.any(tk.raw_waypoints)]] = 0.0
    modes = rng.choice(["follow", "follow", "lag", "overtake"], n_tasks)
    modes[-len(fixed):] = "follow"
    events_a, events_b = [], []
    batch = T.RouteBatch()
    n_batched_calls = 0
    for k in range(n_ticks):
        t = k * DT
        active = []
        for i, (a, b) in enumerate(zip(tasks_a, tasks_b)):
            if a.done or t < a.start_s:
                continue
            if not a.started:
                a.start(t, _me(a.robot_id, pos[i]))
                b.start(t, _me(b.robot_id, pos[i]))
            active.append(i)
        if rng.random() < 0.05:
            modes = rng.choice(["follow", "follow", "lag", "overtake"], n_tasks)
        modes[-len(fixed):] = "follow"
        for i in active:
            assert _state(tasks_a[i]) == _state(tasks_b[i])
        p_a = {}
        for i in active:
            p_a[i] = tasks_a[i].target(t, DT, _me(tasks_a[i].robot_id, pos[i]), {}, events_a.append)
        # the batch copy: a random share through the batch, in a shuffled order; the others per task
        order = [active[j] for j in rng.permutation(len(active))]
        in_batch = [i for i in order if rng.random() < batch_share]
        rest = [i for i in order if i not in in_batch]
        got = {}
        for i in rest:
            got[i] = tasks_b[i].target(t, DT, _me(tasks_b[i].robot_id, pos[i]), {}, events_b.append)
        if in_batch:
            n_batched_calls += 1
            pb, vb = batch.targets([tasks_b[i] for i in in_batch], t, DT, pos[in_batch], events_b.append)
            got.update({i: (pb[j], vb[j]) for j, i in enumerate(in_batch)})
        for i in active:
            assert np.array_equal(p_a[i][0], got[i][0]) and np.array_equal(p_a[i][1], got[i][1]), (k, i)
            assert np.array_equal(np.signbit(p_a[i][1]), np.signbit(got[i][1]))  # even the signs of zeros
            pos[i] = _move(rng, pos[i], p_a[i][0], modes[i])
        for i in active:
            assert _state(tasks_a[i]) == _state(tasks_b[i]), (k, i)
    return tasks_a, tasks_b, events_a, events_b, n_batched_calls


def _key(e):
    return (e.t, e.robot_id, e.kind, repr(e.data))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_equals_per_task_targets_events_and_states(seed):
    tasks_a, tasks_b, ev_a, ev_b, n_batched = _run_both(seed, n_tasks=40, n_ticks=400)
    assert n_batched > 300
    # the run exercised what it claims to: waypoints reached, laps, tasks done mid-run and still running
    kinds = [e.kind for e in ev_a]
    assert kinds.count("waypoint_reached") > 30 and kinds.count("task_done") >= 8
    assert sum(e.kind == "waypoint_reached" and e.data["lap"] > 0 for e in ev_a) >= 10
    done = {tk.robot_id for tk in tasks_a if tk.done}
    assert {"lap0", "lap1", "still", "point"} <= done and len(done) < len(tasks_a)
    assert {tk.route.length for tk in tasks_a if tk.robot_id in ("still", "point")} == {0.0}
    # the same events (the order differs only across robots within a tick: the batch copy is shuffled)
    assert sorted(map(_key, ev_a)) == sorted(map(_key, ev_b))
    for a, b in zip(tasks_a, tasks_b):
        assert _state(a) == _state(b)


def test_batch_alone_keeps_the_per_task_event_order():
    """All tasks through the batch, in list order: the events come in exactly the per-task order."""
    rng = np.random.default_rng(4)
    tasks = [_random_task(rng, i) for i in range(30)]
    twins = copy.deepcopy(tasks)
    pos = rng.normal(0, 1, (30, 3))
    for tk, tw, p in zip(tasks, twins, pos):
        tk.start(0.0, _me(tk.robot_id, p))
        tw.start(0.0, _me(tw.robot_id, p))
    ea, eb = [], []
    batch = T.RouteBatch()
    for k in range(300):
        live = [i for i in range(30) if not tasks[i].done]
        for i in live:
            tasks[i].target(k * DT, DT, _me(tasks[i].robot_id, pos[i]), {}, ea.append)
        if live:
            batch.targets([twins[i] for i in live], k * DT, DT, pos[live], eb.append)
        for i in live:
            pos[i] = pos[i] + 0.7 * (twins[i].carrot.target()[0] - pos[i])
    kinds = [e.kind for e in ea]
    assert kinds.count("task_done") >= 3 and kinds.count("waypoint_reached") > 10
    assert [_key(e) for e in ea] == [_key(e) for e in eb]


def test_batch_after_long_per_task_stretches():
    """Tasks run per task for many ticks between batched ticks (the carrot far past the batch's segment hint,
    or round a closed route behind it): the batch still finds the segment the per-task path finds."""
    rng = np.random.default_rng(7)
    tasks = [T.RouteTask(f"c{i}", rng.normal(0, 4, (4, 3)), 8.0, closed=bool(i % 2), laps=9, tolerance=0.3)
             for i in range(12)]
    twins = copy.deepcopy(tasks)
    pos = rng.normal(0, 1, (12, 3))
    for tk, tw, p in zip(tasks, twins, pos):
        tk.start(0.0, _me(tk.robot_id, p))
        tw.start(0.0, _me(tw.robot_id, p))
    batch = T.RouteBatch()
    k = 0
    for _ in range(25):
        for _ in range(int(rng.integers(1, 60))):  # a stretch per task for the batch copy
            live = [i for i in range(12) if not tasks[i].done]
            for i in live:
                pa = tasks[i].target(k * DT, DT, _me(tasks[i].robot_id, pos[i]), {}, lambda e: None)
                pb = twins[i].target(k * DT, DT, _me(twins[i].robot_id, pos[i]), {}, lambda e: None)
                assert np.array_equal(pa[0], pb[0])
                pos[i] = pos[i] + 0.7 * (pa[0] - pos[i])
            k += 1
        live = [i for i in range(12) if not tasks[i].done]
        pb, vb = batch.targets([twins[i] for i in live], k * DT, DT, pos[live], lambda e: None)
        for j, i in enumerate(live):
            pa, va = tasks[i].target(k * DT, DT, _me(tasks[i].robot_id, pos[i]), {}, lambda e: None)
            assert np.array_equal(pa, pb[j]) and np.array_equal(va, vb[j]), (k, i)
            assert _state(tasks[i]) == _state(twins[i])
            pos[i] = pos[i] + 0.7 * (pa - pos[i])
        k += 1
    assert any(tk.lap >= 1 for tk in tasks if tk.closed)


def test_the_pool_follows_the_list_of_tasks():
    """Lists that shrink, grow, reorder and mostly die: the pool adds new tasks, is rebuilt when mostly dead,
    and the targets stay those of the per-task path."""
    rng = np.random.default_rng(5)
    tasks = [T.GotoTask(f"g{i}", rng.normal(0, 20, 3), 2.0) for i in range(80)]
    twins = copy.deepcopy(tasks)
    pos = rng.normal(0, 1, (80, 3))
    for tk, tw, p in zip(tasks, twins, pos):
        tk.start(0.0, _me(tk.robot_id, p))
        tw.start(0.0, _me(tw.robot_id, p))
    batch = T.RouteBatch()
    pool_sizes = []
    lists = [range(6), range(6)[::-2], range(10), range(80), range(70, 80), range(75, 78), range(40)]
    for k, idx in enumerate(lists * 3):
        idx = list(idx)
        pb, vb = batch.targets([tasks[i] for i in idx], k * DT, DT, pos[idx], lambda e: None)
        for j, i in enumerate(idx):
            pt, vt = twins[i].target(k * DT, DT, _me(twins[i].robot_id, pos[i]), {}, lambda e: None)
            assert np.array_equal(pb[j], pt) and np.array_equal(vb[j], vt)
            assert _state(tasks[i]) == _state(twins[i])
        pool_sizes.append(len(batch._pool))
    # 6, a subset (no growth), 4 more, all 80, then a tenth of them: rebuilt, ...
    assert pool_sizes[:7] == [6, 6, 10, 80, 10, 10, 50]


def _twins(n, seed):
    rng = np.random.default_rng(seed)
    tasks = [T.RouteTask(f"c{i}", rng.normal(0, 2, (3, 3)), 4.0, closed=bool(i % 2), laps=3, tolerance=0.4)
             for i in range(n)]
    pos = rng.normal(0, 1, (n, 3))
    for tk, p in zip(tasks, pos):
        tk.start(0.0, _me(tk.robot_id, p))
    return tasks, copy.deepcopy(tasks), pos


def test_pooled_state_is_the_tasks_state_and_copies_are_their_own():
    """While pooled, a task's carrot state and next_wp live in the batch: the objects read and write it, a
    deepcopy takes the values but not the binding, and a rebuilt pool hands the state back to the objects."""
    tasks, twins, pos = _twins(6, 8)
    batch = T.RouteBatch()
    for k in range(100):
        batch.targets(tasks, k * DT, DT, pos, lambda e: None)
        for tw, p in zip(twins, pos):
            tw.target(k * DT, DT, _me(tw.robot_id, p), {}, lambda e: None)
        pos = pos + 0.5 * (np.array([tk.carrot.target()[0] for tk in tasks]) - pos)
    assert not any(tk.done for tk in tasks)
    assert all(tk._store is batch for tk in tasks) and any(tk.next_wp > 0 for tk in tasks)
    assert [_state(tk) for tk in tasks] == [_state(tw) for tw in twins]
    copies = copy.deepcopy(tasks)
    assert all(c._store is None and c.carrot._store is None for c in copies)
    assert [_state(c) for c in copies] == [_state(tk) for tk in tasks]
    copies[0].carrot.s += 1.0  # the copy's carrot is its own
    assert tasks[0].carrot.s == twins[0].carrot.s != copies[0].carrot.s
    tasks[1].carrot.s += 0.5  # a write to a pooled task's carrot reaches the pool (and so the next tick)
    assert batch.carrot_state[tasks[1]._row, 0] == tasks[1].carrot.s
    batch._reset_pool()
    assert all(tk._store is None for tk in tasks) and tasks[1].carrot.s == twins[1].carrot.s + 0.5


def test_a_task_moved_to_another_batch_or_restarted_leaves_the_first_pool():
    """Two batches take the same tasks in turn (each pools them anew), and a pooled task is started again
    (new route and carrot): the targets stay those of the per-task path."""
    tasks, twins, pos = _twins(8, 9)
    first, second = T.RouteBatch(), T.RouteBatch()
    ev_batch, ev_task = [], []
    for k in range(120):
        if k == 70:  # start two tasks again, from where their robots are
            for i in (2, 5):
                tasks[i].start(k * DT, _me(tasks[i].robot_id, pos[i]))
                twins[i].start(k * DT, _me(twins[i].robot_id, pos[i]))
        live = [i for i in range(8) if not tasks[i].done]
        batch = first if (k // 7) % 2 == 0 else second
        pb, vb = batch.targets([tasks[i] for i in live], k * DT, DT, pos[live], ev_batch.append)
        assert all(tasks[i]._store is batch for i in live)
        for j, i in enumerate(live):
            pt, vt = twins[i].target(k * DT, DT, _me(twins[i].robot_id, pos[i]), {}, ev_task.append)
            assert np.array_equal(pb[j], pt) and np.array_equal(vb[j], vt), (k, i)
            assert _state(tasks[i]) == _state(twins[i])
            pos[i] = pos[i] + 0.6 * (pt - pos[i])
    assert [_key(e) for e in ev_batch] == [_key(e) for e in ev_task]
    assert sum(e.kind == "waypoint_reached" and e.t > 70 * DT for e in ev_batch) >= 5  # after the restarts too


def test_a_lost_position_gives_the_per_task_targets():
    """A robot whose estimate is NaN for a few ticks (a diverged estimator): the comparisons with NaN decide
    as in the per-task path (the carrot jumps to the route's end there), NaNs and all."""
    tasks, twins, pos = _twins(4, 10)
    batch = T.RouteBatch()
    for k in range(40):
        p = pos.copy()
        if 10 <= k < 13:
            p[[0, 3]] = np.nan
        pb, vb = batch.targets(tasks, k * DT, DT, p, lambda e: None)
        for j, tw in enumerate(twins):
            pt, vt = tw.target(k * DT, DT, _me(tw.robot_id, p[j]), {}, lambda e: None)
            assert np.array_equal(pb[j], pt, equal_nan=True) and np.array_equal(vb[j], vt, equal_nan=True), (k, j)
            assert repr(_state(tasks[j])) == repr(_state(tw))  # v_now is NaN there on both paths
        pos = pos + 0.6 * (pb - pos)
    assert tasks[0].carrot.s == tasks[0].carrot.total and tasks[1].carrot.s < tasks[1].carrot.total


def test_route_sampling_matches_the_reference_loop():
    """The vectorised dense sampling gives the points of the original loop over legs and steps."""
    rng = np.random.default_rng(6)
    for _ in range(200):
        w = rng.normal(0, float(rng.choice([0.1, 5.0, 40.0])), (int(rng.integers(1, 7)), 3))
        if rng.random() < 0.4:
            w = np.round(w)
        spacing = float(rng.choice([0.1, 0.2, 0.5]))
        r = Route(w, spacing=spacing)
        dense = [w[0]]
        for a, b in zip(w[:-1], w[1:]):
            n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
            dense += [a + (b - a) * k / n for k in range(1, n + 1)]
        assert np.array_equal(r.points, np.array(dense))
        assert r.points.shape[0] == 1 or np.max(np.linalg.norm(np.diff(r.points, axis=0), axis=1)) <= spacing + 1e-12


class _Me:
    """The part of a StateEstimate a route task reads."""

    def __init__(self, p):
        self.position = tuple(p)


def _bench(m=1000, ticks=100, repeats=5):
    """Median time of one guidance tick for m goto tasks whose robots follow their carrots: per task vs batched
    (the same list every tick, or a list that loses one task every tick), and of pooling m new tasks."""
    rng = np.random.default_rng(0)
    base = [T.GotoTask(f"d{i}", rng.uniform(-100, 100, 3) * [1, 1, 0.05], 5.0) for i in range(m)]
    pos0 = rng.uniform(-100, 100, (m, 3)) * [1, 1, 0.05]
    t0 = time.perf_counter()
    for tk, p in zip(base, pos0):
        tk.start(0.0, _me(tk.robot_id, p))
    start_us = (time.perf_counter() - t0) / m * 1e6
    per_task, batched, shrinking, pooling = [], [], [], []
    for _ in range(repeats):
        tasks, pos, mes, dt_sum = copy.deepcopy(base), pos0.copy(), [_Me(p) for p in pos0], 0.0
        for k in range(ticks):
            t0 = time.perf_counter()
            out = [tk.target(k * DT, DT, me, {}, lambda e: None) for tk, me in zip(tasks, mes)]
            dt_sum += time.perf_counter() - t0
            for me, (p_tar, _) in zip(mes, out):  # the robot follows its carrot
                me.position = tuple(p_tar)
        per_task.append(dt_sum / ticks)
        for keep, times in ((slice(None), batched), ("shrink", shrinking)):
            tasks, pos, batch, dt_sum = copy.deepcopy(base), pos0.copy(), T.RouteBatch(), 0.0
            t0 = time.perf_counter()
            batch.targets(tasks, 0.0, DT, pos, lambda e: None)
            if keep != "shrink":
                pooling.append(time.perf_counter() - t0)
            for k in range(1, ticks):
                sel = slice(k, None) if keep == "shrink" else keep
                t0 = time.perf_counter()
                p_tar, _ = batch.targets(tasks[sel], k * DT, DT, pos[sel], lambda e: None)
                dt_sum += time.perf_counter() - t0
                pos[sel] = p_tar
            times.append(dt_sum / (ticks - 1))
    med = lambda x: np.median(x) * 1e3  # noqa: E731
    print(f"M = {m} goto tasks (routes of {np.mean([len(tk.route.points) for tk in base]):.0f} points on average), "
          f"robots following their carrots; task start (Route + Carrot) {start_us:.0f} us each")
    print(f"one tick, medians of {repeats} x {ticks} ticks: per task {med(per_task):.2f} ms; batched "
          f"{med(batched):.3f} ms ({med(per_task) / med(batched):.0f}x); batched with one task fewer each tick "
          f"{med(shrinking):.3f} ms; first call (pooling {m} routes) {med(pooling):.2f} ms")


if __name__ == "__main__":
    _bench(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
