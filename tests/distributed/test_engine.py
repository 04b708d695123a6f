"""The engine choice (qjulia.distributed.engine, the --workers / --scheduler flags): in-process
by default, a LocalCluster of single-threaded workers, an existing cluster by its address;
a task's error reaches the driver; a cluster that cannot be reached is one line, exit 2."""
import json
import math
import os
import subprocess
import sys

import pytest

from conftest import EXAMPLES, ROOT, decode_png
from qjulia.cli import main
from qjulia.distributed.engine import EngineError, InProcess, counting_compiles, open_engine


def _numba_threads(_):
    import numba
    return os.getpid(), numba.config.NUMBA_NUM_THREADS


def _boom(x):
    raise ZeroDivisionError(f"task {x} failed")


def _compiles_one(x):
    import numba

    @numba.njit(cache=False)
    def twice(y):
        return 2.0 * y
    return twice(x)


def test_a_worker_counts_what_it_compiles(dask2):
    """counting_compiles on a worker: a task that compiles a kernel says 1 kernel and its CPU
    seconds (above zero); one that compiles nothing says 0 (the job adds these up)."""
    got = dict(dask2.run(counting_compiles, [(_compiles_one, 1.5), (math.sqrt, 9.0)]))
    assert got[0][0] == 3.0 and got[0][1] == 1 and got[0][2] > 0
    assert got[1] == (3.0, 0, 0.0)


def test_a_task_does_not_count_what_other_threads_compile():
    """counting_compiles counts the calling thread's compilations: a task on one thread of a
    multi-threaded worker (an external --scheduler cluster's) while another thread compiles a
    kernel says 0 kernels; the compiling thread's own task says 1."""
    import threading
    started, compiled, counted = threading.Event(), threading.Event(), {}

    def waits():     # inside counting_compiles: its counts taken before the other thread compiles
        started.set()
        assert compiled.wait(60)
        return "waited"

    def idle_task():
        counted["idle"] = counting_compiles(waits)

    t = threading.Thread(target=idle_task)
    t.start()
    assert started.wait(60)
    counted["compiling"] = counting_compiles(_compiles_one, 2.5)
    compiled.set()
    t.join(60)
    assert counted["compiling"][:2] == (5.0, 1) and counted["idle"] == ("waited", 0, 0.0)


def _span(seconds):
    import time
    t0 = time.time()
    time.sleep(seconds)
    return t0, time.time()


def test_the_first_task_of_a_new_kind_runs_alone_once_per_cluster(dask2):
    """run_counted (a bricked job's tasks on a cluster): while the cluster has not run a task of
    a kind, the middle task of the kind runs alone and every other starts after it ends (one
    worker compiles, the others load the cache), whatever other kinds ran before; after that
    the kind's tasks run side by side on the two workers, in a later job too. A lone task that
    compiled nothing marks the cluster's cache warm: a new kind then runs side by side at once."""
    from qjulia.distributed.meshjob import run_counted
    dask2.warm_kinds -= {"sleeper", "napper"}
    dask2.cache_warm = False
    compiled = {"kernels": 0, "cpu_seconds": 0.0}
    names = [f"sleeper-{i}" for i in range(3)]
    first = dict(run_counted(dask2, _span, "sleeper", [(0.4,)] * 3, names, compiled))
    assert sorted(first) == [0, 1, 2] and compiled["kernels"] == 0 and "sleeper" in dask2.warm_kinds
    assert all(first[i][0] >= first[1][1] for i in (0, 2))
    again = dict(run_counted(dask2, _span, "sleeper", [(0.8,)] * 2, names[:2], compiled))
    assert max(a for a, _ in again.values()) < min(b for _, b in again.values())    # they overlap
    assert dask2.cache_warm
    other = dict(run_counted(dask2, _span, "napper", [(0.8,)] * 2, ["napper-0", "napper-1"], compiled))
    assert max(a for a, _ in other.values()) < min(b for _, b in other.values())    # a new kind, warm cache


#: a driver script whose main module imports numba at its top: multiprocessing's spawn imports
#: it again in each worker, before the nanny sets the worker's env (NUMBA_NUM_THREADS=1)
NUMBA_AT_THE_TOP = """
import json
import numba
from qjulia.distributed.engine import open_engine

def task():
    from numba.np.ufunc import parallel
    threads = numba.config.NUMBA_NUM_THREADS
    parallel._launch_threads()   # the pool starts, as when a parallel kernel loads from the cache

    @numba.njit(cache=False)     # a compilation after that: numba re-reads its env
    def inc(x):
        return x + 1
    return threads, numba.get_num_threads(), inc(1)

if __name__ == "__main__":
    with open_engine(workers=1) as e:
        print(json.dumps([r for _, r in e.run(task, [()])]))
"""


def test_a_worker_holds_numba_to_one_thread_when_the_driver_imported_numba(tmp_path):
    """A driver whose main module imports numba (a script importing qjulia's job modules):
    its workers' numba still runs one thread, and a compilation after the thread pool started
    works (it raised "Cannot set NUMBA_NUM_THREADS ... once the threads have been launched")."""
    script = tmp_path / "driver.py"
    script.write_text(NUMBA_AT_THE_TOP)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("NUMBA_NUM_THREADS", None)
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert json.loads(p.stdout.strip().splitlines()[-1]) == [[1, 1, 2]]


def test_default_is_in_process_in_order():
    with open_engine() as e:
        assert isinstance(e, InProcess) and not e.distributed and e.workers == 1
        assert list(e.run(math.sqrt, [(4.0,), (9.0,)])) == [(0, 2.0), (1, 3.0)]


def test_local_cluster_workers_are_single_threaded_processes(dask2):
    assert dask2.workers == 2 and "2 single-threaded worker processes" in dask2.describe
    got = dict(r for _, r in dask2.run(_numba_threads, [(i,) for i in range(8)]))
    assert set(got.values()) == {1} and os.getpid() not in got


def _diagnostics(dask_worker):
    """This worker's Dask settings (CLUSTER_CONFIG's keys) and whether its profiler sampled."""
    import dask
    from qjulia.distributed.engine import CLUSTER_CONFIG
    return {k: dask.config.get(k) for k in CLUSTER_CONFIG}, bool(dask_worker.profile_recent["count"])


def test_the_local_cluster_runs_without_distributed_s_diagnostics_load(dask2):
    """The LocalCluster open_engine starts keeps Dask's own diagnostics quiet (CLUSTER_CONFIG)
    in every worker process (a nanny hands its configuration to its worker) and on the
    scheduler (in this process), and leaves this process's own configuration as it was."""
    import time

    import dask
    from qjulia.distributed.engine import CLUSTER_CONFIG
    time.sleep(0.3)     # a profiler sampling every 10 ms would have counted by now
    got = dask2.client.run(_diagnostics)
    assert len(got) == 2
    for cfg, profiled in got.values():
        assert cfg == CLUSTER_CONFIG and not profiled
    sched = dask2.cluster.scheduler
    assert sched._tick_interval == 0.2
    assert dask.config.get("distributed.worker.profile.enabled") is True


def test_a_task_error_reaches_the_driver(dask2):
    with pytest.raises(ZeroDivisionError, match="task 3 failed"):
        list(dask2.run(_boom, [(3,)]))


def test_an_existing_cluster_by_its_address(dask2, tmp_path, capsys):
    addr = dask2.cluster.scheduler_address
    with open_engine(scheduler=addr) as e:
        assert e.distributed and e.workers == 2 and addr in e.describe
        assert sorted(i for i, _ in e.run(math.sqrt, [(1.0,), (2.0,), (3.0,)])) == [0, 1, 2]
    argv = ["animate", str(EXAMPLES / "classic.toml"), "--frames", "2", "--size", "32x32", "--ssaa", "1",
            "--orbit", "30"]
    assert main(argv + ["-o", f"{tmp_path}/a/", "--scheduler", addr]) == 0
    assert main(argv + ["-o", f"{tmp_path}/b/", "-q"]) == 0
    out, err = capsys.readouterr()
    assert f"engine: the Dask cluster at {addr}" in err
    for n in ("frame_00000.png", "frame_00001.png"):
        assert decode_png((tmp_path / "a" / n).read_bytes()).tolist() == decode_png((tmp_path / "b" / n).read_bytes()).tolist()


def test_unreachable_scheduler_is_one_line():
    with pytest.raises(EngineError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        with open_engine(scheduler="tcp://127.0.0.1:9", timeout=2):
            pass
    with pytest.raises(EngineError, match="not both"):
        with open_engine(workers=2, scheduler="tcp://127.0.0.1:9"):
            pass


def test_guided_bundles_cover_the_tasks_in_order_and_shrink_to_single_tasks():
    """guided_groups: consecutive bundles covering every task once; each bundle (but a lone
    task over its share) within 1 / (share * workers) of the cost still to run and within the
    cap; the last bundles single tasks; one worker: no bundling."""
    from qjulia.distributed.engine import guided_groups
    costs = sorted([2.0, 1.5] + [0.05] * 40 + [0.01] * 60, reverse=True)
    for cap in (math.inf, 0.2):
        sizes = guided_groups(costs, 2, share=2, cap=cap)
        assert sum(sizes) == len(costs) and min(sizes) >= 1
        assert 10 < len(sizes) < len(costs) // 2
        rem, at = sum(costs), 0
        for m in sizes:
            got = sum(costs[at:at + m])
            assert m == 1 or got <= min(rem / 4, cap) + 1e-12
            rem -= got
            at += m
        assert sizes[:2] == [1, 1] and sizes[-3:] == [1, 1, 1]
    assert max(guided_groups(costs, 2, cap=0.1)) <= 10 < max(guided_groups(costs, 2))
    assert guided_groups(costs, 1) == [1] * len(costs) and guided_groups([], 2) == []


def _pid_of(x):
    import time
    time.sleep(0.02)        # long enough that one worker does not finish them all alone
    return os.getpid(), x * x


def test_bundled_tasks_on_a_cluster_give_every_result_by_its_index(dask2):
    """run_counted with costs: fewer Dask tasks than tasks (bundles), every task's own result
    at its own index, tasks made lazily (bricks.Tasks) taken in their order, run on both
    workers."""
    from distributed import get_task_stream

    from qjulia.distributed.bricks import Tasks
    from qjulia.distributed.meshjob import run_counted
    dask2.warm_kinds.add("square")
    n = 40
    made = []

    def make():
        for i in range(n):
            made.append(i)
            yield (i,)
    compiled = {"kernels": 0, "cpu_seconds": 0.0}
    with get_task_stream(dask2.client) as ts:
        got = dict(run_counted(dask2, _pid_of, "square", Tasks(n, make()), [f"square-{i}" for i in range(n)],
                               compiled, costs=[1.0] * n))
    assert made == list(range(n)) and sorted(got) == list(range(n))
    assert all(got[i][1] == i * i for i in range(n))
    assert len({p for p, _ in got.values()}) == 2
    assert 4 < len(ts.data) < n // 2


def _arrays(i):
    import numpy as np
    return {f"a{k}": np.full(1000 + k, float(i)) for k in range(20)}


def test_an_older_engine_fetches_its_results_with_a_newer_one_open(dask2):
    """Two clusters in one process (the scaling bench holds a 1-worker and a 2-worker one):
    the older engine's results come back right while a newer client is open (its results
    fetched on its own client's loop: on the newest client's, the two threads wrote one
    connection at once and a result never came)."""
    import threading
    with open_engine(workers=1) as newer:
        assert sorted(i for i, _ in newer.run(_arrays, [(0,)])) == [0]
        got = {}

        def fetch():
            for rep in range(3):
                for i, r in dask2.run(_arrays, [(i,) for i in range(40)]):
                    got[(rep, i)] = float(r["a7"][0])
        t = threading.Thread(target=fetch, daemon=True)
        t.start()
        t.join(120)
        assert not t.is_alive() and got == {(rep, i): float(i) for rep in range(3) for i in range(40)}


def _total(a):
    return float(a.sum())


def test_tasks_sent_in_one_graph_say_no_large_graph_warning(dask2):
    """Tasks of large arrays go to the scheduler several in a graph (over distributed's 10 MB
    large-graph threshold together): every result, and no warning (the CLI shows warnings)."""
    import warnings

    import numpy as np
    tasks = [(np.full(500_000, float(i)),) for i in range(12)]       # 4 MB each
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        got = dict(dask2.run(_total, tasks))
    assert got == {i: 500_000.0 * i for i in range(12)}
    assert not [x for x in w if "large graph" in str(x.message)]


def test_a_task_list_that_makes_fewer_or_more_than_it_announced_is_an_error(dask2):
    """DaskEngine.run with a lazy task list whose len() is wrong: an error, never a job cut short
    in silence (the tail of a short list had gone unsent, results missing) nor results without
    an index."""
    from qjulia.distributed.bricks import Tasks
    for n, made in ((6, 4), (3, 5)):
        with pytest.raises(RuntimeError, match="announced"):
            list(dask2.run(_pid_of, Tasks(n, iter([(i,) for i in range(made)]))))
    assert sorted(i for i, _ in dask2.run(_pid_of, Tasks(3, iter([(i,) for i in range(3)])))) == [0, 1, 2]
