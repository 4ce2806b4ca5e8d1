"""Coupled evaluations as tasks: in this process, or on dask.distributed workers.

A `Request` is one coupled co-simulation as plain data: the scene file's text, the load-case
scene's text, the FMU pair's bytes (each a `Payload`: file name, SHA-256 and contents), the
design, KS settings and end time; never a path, so a worker on another machine, with no
shared file system, runs it.  `evaluate(request)` writes each payload once per content into
this process's task folder (`task_folder()`: ``<build folder>/tasks/content-<sha256[:16]>/
<file name>``, the build folder being ``$FLEXDESIGN_BUILD_DIR`` or ``~/.cache/flexdesign/fmus``;
a copy is checked against its digest once per process), runs the request there through
`driver.evaluators.CoupledEvaluator` and returns an `Outcome` (the Evaluation, or the error as
text: a failed case never raises out of a task).  Each process keeps one evaluator per scene,
FMU pair and settings, whose FMU instances stay instantiated and are reset (fmi2Reset) between
evaluations; a process-wide lock runs one evaluation at a time (pythonfmu instances share the
interpreter).  Content folders no process has used for `fmu_common.kernel_loader.STALE_DAYS` are removed.

`SerialRunner` runs the requests one after the other in this process; `DaskRunner` on a
dask.distributed cluster: a LocalCluster with one single-threaded worker process per core
by default, or the scheduler at an address.  The DaskRunner sends each FMU's bytes once per
client (`Client.scatter` to every worker, the tasks name them by digest and get them as a
dependency), the scene texts (a few kB) with each task.  It checks first that every worker
runs the same engine as this process (`engine()`: the SHA-256 of every source file of the
engine packages and the versions of Python and the numerical dependencies), naming what
differs.  Both runners return the outcomes in request order and report each one as it
completes; a worker lost during a task (the scheduler retries it on another worker first) is
the failure of that request only.
"""
import dataclasses
import hashlib
import os
import platform
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

#: the packages whose sources a request runs on (compared between the client and every worker)
ENGINE_PACKAGES = ('driver', 'flexmbs', 'hydraulics', 'fmu_common')
#: the dependencies whose versions the results depend on (compared as well)
ENGINE_DEPENDENCIES = ('numpy', 'scipy', 'numba', 'CoolProp', 'fmpy', 'pythonfmu')


def sha256(data):
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class Payload:
    """A file as a task carries it: its name, the SHA-256 of its bytes and the bytes `data` (None in a
    task whose runner ships them separately, see DaskRunner).  Payloads are equal by name and digest."""
    name: str
    sha256: str
    data: bytes = field(default=None, repr=False, compare=False)

    @classmethod
    def of(cls, path):
        data = Path(path).read_bytes()
        return cls(Path(path).name, sha256(data), data)

    def without_data(self):
        return Payload(self.name, self.sha256)


@dataclass(frozen=True)
class Request:
    """One coupled evaluation: the `scene` file (a Payload) and its FMU pair `fmus` = (hydraulic, mechanism)
    Payloads, optionally in the load case whose scene file is `case`; design values [scene units]; stress
    limit [Pa]; KS ρ; end time [s] (None: the scene's); `directions`: with the gradients."""
    name: str
    scene: Payload
    fmus: tuple
    design: tuple
    stress_limit: float
    ks_rho: float
    case: Payload = None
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
_FILES, _SCENES, _EVALUATORS = {}, {}, {}


def task_folder():
    """Where this process keeps the files of the requests it runs: <build folder>/tasks."""
    from driver.build_fmus import build_folder
    return build_folder() / 'tasks'


def local_file(payload, shipped=None):
    """The payload as the file `<task folder>/content-<sha256[:16]>/<name>`, written once per content (its
    bytes: `payload.data`, else `shipped[payload.sha256]`) and checked against the digest once per process."""
    from fmu_common.kernel_loader import LAST_USED, prune_stale
    if Path(payload.name).name != payload.name or payload.name in ('', '.', '..', LAST_USED):
        raise ValueError(f"a payload is named by a plain file name, got {payload.name!r}")
    if payload not in _FILES:
        folder = task_folder() / f'content-{payload.sha256[:16]}'
        path = folder / payload.name
        if not (path.is_file() and sha256(path.read_bytes()) == payload.sha256):
            data = payload.data if payload.data is not None else shipped[payload.sha256]
            if sha256(data) != payload.sha256:
                raise ValueError(f"{payload.name}: received bytes with SHA-256 {sha256(data)}, "
                                 f"not the requested {payload.sha256}")
            folder.mkdir(parents=True, exist_ok=True)
            fd, partial = tempfile.mkstemp(dir=folder, suffix='.part')
            with os.fdopen(fd, 'wb') as fh:
                fh.write(data)
            os.replace(partial, path)            # atomic: another process never reads half a file
        (folder / LAST_USED).touch()
        prune_stale(folder.parent, 'content', folder)
        _FILES[payload] = path
    return _FILES[payload]


def _scene(payload):
    """The scene of a payload, loaded once per content in this process."""
    from driver.scenes import load_scene
    if payload not in _SCENES:
        _SCENES[payload] = load_scene(local_file(payload))
    return _SCENES[payload]


def evaluate(request, shipped=None):
    """Run a request in this process (kept, reset FMU instances); the FMU bytes are in the request's payloads
    or in `shipped` (digest -> bytes); every exception becomes the Outcome's error."""
    from driver.evaluators import CoupledEvaluator
    t0 = time.perf_counter()
    worker = f'{os.uname().nodename}:{os.getpid()}'
    with _LOCK:
        try:
            scene = _scene(request.scene)
            key = (request.scene, request.fmus, request.stress_limit, request.ks_rho, request.end_time)
            if key not in _EVALUATORS:
                fmus = tuple(str(local_file(p, shipped)) for p in request.fmus)
                _EVALUATORS[key] = CoupledEvaluator(scene, request.stress_limit, request.ks_rho,
                                                    end_time=request.end_time, fmus=fmus, keep_instances=True)
            case = _scene(request.case) if request.case else None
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


def engine():
    """What this process runs a request with: {'versions': Python and ENGINE_DEPENDENCIES, 'sources':
    '<package>/<file>' -> SHA-256 of every source file of ENGINE_PACKAGES (None: the package is missing)}."""
    from driver.build_fmus import BuildError, module_source
    versions = {'python': platform.python_version()}
    for name in ENGINE_DEPENDENCIES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    sources = {}
    for name in ENGINE_PACKAGES:
        try:
            root = module_source(name)
        except BuildError:
            sources[name] = None
            continue
        files = sorted(root.rglob('*.py')) if root.is_dir() else [root]
        sources |= {f'{name}/{f.relative_to(root)}' if root.is_dir() else f.name: sha256(f.read_bytes())
                    for f in files if '__pycache__' not in f.parts}
    return {'versions': versions, 'sources': sources}


def engine_differences(here, there):
    """What differs between this process's engine() and another's, one phrase each."""
    out = [f'{name} {there["versions"].get(name)} there, {v} here' for name, v in here['versions'].items()
           if there['versions'].get(name) != v]
    mine, theirs = here['sources'], there['sources']
    for name in sorted(mine.keys() | theirs.keys()):
        if mine.get(name) != theirs.get(name):
            out.append(f'{name} ' + ('missing there' if theirs.get(name) is None else
                                     'only there' if mine.get(name) is None else 'differs'))
    return out


class DaskRunner:
    """The requests as tasks on dask.distributed: a LocalCluster of `workers` single-threaded worker
    processes (default: one per core), or the running scheduler at `scheduler` (an address such as
    tcp://host:8786), whose workers need no access to this machine's files but must run the same engine
    (checked here).  Each FMU's bytes go to the workers once per runner (`shipped`: digest -> Future)."""

    #: differences named per worker in the engine mismatch error
    NAMED = 8

    def __init__(self, scheduler=None, workers=None):
        from distributed import Client, LocalCluster
        if scheduler:
            self.cluster, self.client = None, Client(scheduler)
        else:
            self.cluster = LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                                        dashboard_address=None)
            self.client = Client(self.cluster)
        here = engine()
        engines = self.client.run(engine)
        if not engines:
            self.close()
            raise RuntimeError(f"the dask scheduler at {scheduler} has no workers; start one there with "
                               f"`dask worker {scheduler}`")
        differ = {w: engine_differences(here, e) for w, e in engines.items()}
        differ = {w: d for w, d in differ.items() if d}
        if differ:
            self.close()
            raise RuntimeError("dask workers run another flexdesign engine than this process (install the same "
                               "flexdesign and dependencies on every worker): " + '; '.join(
                                   f"{w}: {', '.join(d[:self.NAMED])}"
                                   + (f' and {len(d) - self.NAMED} more' if len(d) > self.NAMED else '')
                                   for w, d in differ.items()))
        self.workers = len(engines)
        self.shipped = {}

    def _ship(self, requests):
        """The requests with their FMU payloads named by digest only, and {digest: Future} of the FMUs they
        need, each one's bytes scattered to every worker on its first use by this runner."""
        needed = {}
        for payload in {p for r in requests for p in r.fmus}:
            if payload.sha256 not in self.shipped:
                self.shipped[payload.sha256] = self.client.scatter(payload.data, broadcast=True, hash=False)
            needed[payload.sha256] = self.shipped[payload.sha256]
        return [dataclasses.replace(r, fmus=tuple(p.without_data() for p in r.fmus)) for r in requests], needed

    def map(self, requests, report=report_outcome):
        from distributed import as_completed
        tasks, shipped = self._ship(requests)
        futures = self.client.map(evaluate, tasks, shipped=shipped, pure=False)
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
