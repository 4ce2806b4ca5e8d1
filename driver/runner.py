"""Coupled evaluations as tasks: in this process, or on dask.distributed workers.

A `Request` is one coupled co-simulation as plain data (scene file, load-case scene
file, FMU pair, design, KS settings, end time); `evaluate(request)` runs it in the
calling process through `driver.optimize.CoupledEvaluator` and returns an `Outcome`
(the Evaluation, or the error as text: a failed case never raises out of a task).
Each process keeps one evaluator per scene, FMU pair and settings, whose FMU instances
stay instantiated and are reset (fmi2Reset) between evaluations; a process-wide lock
runs one evaluation at a time (pythonfmu instances share the interpreter).

`SerialRunner` runs the requests one after the other in this process; `DaskRunner` on a
dask.distributed cluster: a LocalCluster with one single-threaded worker process per core
by default, or the scheduler at an address.  Both return the outcomes in request order
and report each one as it completes; a worker lost during a task (the scheduler retries
it on another worker first) is the failure of that request only.
"""
import hashlib
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path



@dataclass(frozen=True)
class Request:
    """One coupled evaluation: `scene_file` (its FMU pair `fmus` = (hydraulic, mechanism)), optionally in
    the load case written to `case_file`; design values [scene units]; stress limit [Pa]; KS ρ; end time
    [s] (None: the scene's); `directions`: with the gradients."""
    name: str
    scene_file: str
    fmus: tuple
    design: tuple
    stress_limit: float
    ks_rho: float
    case_file: str = None
    end_time: float = None
    directions: bool = True


@dataclass
class Outcome:
    """What became of a request: its Evaluation or the error; where and how long [s] it ran."""
    name: str
    evaluation: object = None
    error: str = None
    worker: str = ''
    wall: float = 0.0


_LOCK = threading.Lock()
_SCENES, _EVALUATORS = {}, {}


def _scene(path):
    """The scene of a file, loaded once per content in this process."""
    from flexmbs.scene import load_scene
    key = (path, hashlib.sha256(Path(path).read_bytes()).hexdigest())
    if key not in _SCENES:
        _SCENES[key] = load_scene(path)
    return _SCENES[key]


def evaluate(request):
    """Run a request in this process (kept, reset FMU instances); every exception becomes the Outcome's error."""
    from driver.optimize import CoupledEvaluator
    t0 = time.perf_counter()
    worker = f'{os.uname().nodename}:{os.getpid()}'
    with _LOCK:
        try:
            scene = _scene(request.scene_file)
            key = (request.scene_file, id(scene), request.fmus, request.stress_limit, request.ks_rho,
                   request.end_time)
            if key not in _EVALUATORS:
                _EVALUATORS[key] = CoupledEvaluator(scene, request.stress_limit, request.ks_rho,
                                                    end_time=request.end_time, fmus=request.fmus,
                                                    keep_instances=True)
            case = _scene(request.case_file) if request.case_file else None
            evaluation = _EVALUATORS[key](list(request.design), request.directions, case)
        except Exception as exc:             # noqa: BLE001  (reported per request, the others go on)
            return Outcome(request.name, error=f'{type(exc).__name__}: {exc}', worker=worker,
                           wall=time.perf_counter() - t0)
    return Outcome(request.name, evaluation, worker=worker, wall=time.perf_counter() - t0)


def report_outcome(done, total, outcome, stream=None):
    """One line per completed request (the runners' `report(done, total, outcome)`: a study's requests are
    reported as they complete, the steps of each run by its own Progress)."""
    import sys
    state = 'ok' if outcome.error is None else f'FAILED: {outcome.error.splitlines()[0]}'
    print(f'  [{done}/{total}] {outcome.name}: {state} ({outcome.wall:.1f} s on {outcome.worker})',
          file=stream or sys.stderr, flush=True)


class SerialRunner:
    """The requests one after the other in this process."""

    def map(self, requests, report=report_outcome):
        outcomes = []
        for request in requests:
            outcomes.append(evaluate(request))
            if report:
                report(len(outcomes), len(requests), outcomes[-1])
        return outcomes

    def close(self):
        pass


def _tree():
    """The flexdesign tree this process imports (checked on every worker)."""
    return str(Path(__file__).resolve().parent.parent)


class DaskRunner:
    """The requests as tasks on dask.distributed: a LocalCluster of `workers` single-threaded worker
    processes (default: one per core), or the running scheduler at `scheduler` (an address such as
    tcp://host:8786), whose workers must import this tree and see its build/ folder."""

    def __init__(self, scheduler=None, workers=None):
        from distributed import Client, LocalCluster
        if scheduler:
            self.cluster, self.client = None, Client(scheduler)
        else:
            self.cluster = LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                                        dashboard_address=None)
            self.client = Client(self.cluster)
        trees = self.client.run(_tree)
        other = {w: t for w, t in trees.items() if t != _tree()}
        if other:
            self.close()
            raise RuntimeError(f"dask workers import another flexdesign tree than {_tree()}: {other}")
        self.workers = len(trees)

    def map(self, requests, report=report_outcome):
        from distributed import as_completed
        futures = self.client.map(evaluate, requests, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        outcomes = [None] * len(requests)
        for done, future in enumerate(as_completed(futures), 1):
            i = index[future.key]
            if future.status == 'finished':
                outcomes[i] = future.result()
            else:                            # the task itself never raises: its worker was lost
                outcomes[i] = Outcome(requests[i].name, error=f'{type(future.exception()).__name__}: '
                                                              f'{future.exception()}')
            if report:
                report(done, len(requests), outcomes[i])
        return outcomes

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def add_cluster_arguments(parser):
    """--scheduler and --workers of the commands that run on a runner."""
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='a running dask.distributed scheduler, e.g. tcp://host:8786 (default: a LocalCluster)')
    parser.add_argument('--workers', type=int, default=None,
                        help='LocalCluster worker processes (default: one per core; 0: run in this process)')


def make_runner(scheduler=None, workers=None):
    """SerialRunner for workers = 0 (and no scheduler), else a DaskRunner."""
    if workers == 0 and not scheduler:
        return SerialRunner()
    return DaskRunner(scheduler, workers)
