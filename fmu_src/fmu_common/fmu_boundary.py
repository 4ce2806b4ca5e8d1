"""The FMI boundary shared by the project's FMU adapters (bundled next to them in resources/).

:class:`CheckedSlave` is a pythonfmu ``Fmi2Slave`` that

* follows the FMI 2.0 co-simulation call order: instantiated -> initialisation mode ->
  stepping -> terminated; a call out of order (doStep before initialisation, a second
  terminate, a fixed parameter set after initialisation) is refused;
* refuses an unknown value reference, a value of the wrong type, setting an output, and
  a non-finite Real; each refusal is logged at Error naming the variable and the value,
  then raised as :class:`FmiCallError`, which the project's pythonfmu wrapper
  (fmu_wrapper/) answers with fmi2Error, leaving the instance usable;
* steps transactionally: a step is refused before any work (Discard) if the step size is not
  finite and positive, if its communication point is not the FMU's time (the start time, then
  the end of the last step taken, or the time of an FMU state set: a host may not jump ahead
  or back), or the subclass's ``step_limit`` refuses it; a step that fails or
  produces a non-finite output is answered with Discard and the FMU is put back at its
  last good state, so the host may retry with a smaller step; repeating the discarded
  step unchanged (same time, no smaller step, no input changed, no FMU state set) is
  answered with Error: fmpy and fmusim retry a Discard that does not set fmi2Terminated
  forever;
* never returns a non-finite output with OK: after initialisation and after each step
  every Real output is checked.

A subclass implements ``initialize()`` (build the model from the parameters; raise
``ValueError`` naming the parameter), ``advance(t, dt)`` (raise one of ``step_errors``),
``save()`` / ``restore(state)`` (everything that determines the continuation) and may
override ``step_limit(dt)``; it calls ``apply_start_values()`` once its variables are registered.
``check_runtime`` compares the running Python with the requirements the build wrote into
resources/requirements.json.  ``resources/start_values.json`` ({variable name: value}, written by
the SSP export into its copy of the FMU, with the same start attributes in that copy's
modelDescription) replaces the adapter's own start values of parameters and inputs: the FMUs of an
SSP file start as the system says in any host, whether it applies the file's parameter sets or not.
"""
import importlib.metadata
import json
import math
import sys
from pathlib import Path
from typing import NamedTuple

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

#: file next to this module in the FMU's resources (written by build.py)
REQUIREMENTS = "requirements.json"
#: start values of parameters and inputs that replace the adapter's own, in the resources (driver/ssp.py)
START_VALUES = "start_values.json"

#: inputs and parameters with a larger magnitude are named when an output overflows
SUSPECT_MAGNITUDE = 1e150
#: relative (and absolute, in s) tolerance of a communication point against the FMU's time: the round-off of a
#: host that sums its steps or multiplies them out
TIME_TOLERANCE = 1e-12


class FmiCallError(RuntimeError):
    """An FMI call refused by the slave (logged at Error before it is raised)."""


def check_runtime(resources: Path) -> None:
    """Raise ImportError listing what differs from resources/requirements.json: the Python
    version (major.minor, the wrapper binary links that libpython) and missing packages."""
    path = Path(resources) / REQUIREMENTS
    if not path.is_file():              # in the repository, not in an FMU
        return
    req = json.loads(path.read_text())
    problems = []
    running = f"{sys.version_info.major}.{sys.version_info.minor}"
    if running != req["python"]:
        problems.append(f"Python {req['python']} (running {running} at {sys.executable})")
    for package, built_with in req["packages"].items():
        try:
            importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            problems.append(f"package {package} (built with {built_with}; pip install '{package}=={built_with}')")
    if problems:
        raise ImportError(f"{req['fmu']} FMU: missing runtime requirements: {'; '.join(problems)} "
                          f"(all requirements: {path})")


_TYPES = {"real": Real, "integer": Integer, "boolean": Boolean, "string": String}
_PHASES = ("instantiated", "initialisation mode", "stepping", "terminated")
#: the phases in which a fixed parameter may be set
_BEFORE_INITIALISATION = _PHASES[:2]


#: the largest finite float: the default closed range [-LARGEST, LARGEST] of a settable Real refuses NaN and ±inf
LARGEST = sys.float_info.max


class Settable(NamedTuple):
    """A settable Real (a parameter or an input with a setter) as fmi2SetReal checks it in one comparison
    lower <= value <= upper (its bounds, else ±LARGEST: false for NaN and ±inf, TypeError for a non-number)."""
    setter: object
    lower: float
    upper: float
    input_getter: object   # the getter of an input (a changed value clears the discarded step), None otherwise


class RealTable(NamedTuple):
    """The Real variables of a slave by value reference, for fmi2SetReal / fmi2GetReal without per-call lookups."""
    getters: dict          # value reference -> getter of every Real variable
    settable: dict         # value reference -> Settable, every settable Real (before initialisation)
    stepping: dict         # the same without the fixed parameters (after fmi2ExitInitializationMode)
    outputs: list          # (name, getter) of every Real output


class CheckedSlave(Fmi2Slave):
    """Fmi2Slave with FMI call order, value checks and transactional steps (see module doc)."""

    #: exceptions of ``advance`` that mean "step failed, state restored, Discard"
    step_errors: tuple = (ValueError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.phase = "instantiated"
        #: (t, dt) of the last discarded step while nothing changed since, else None
        self.discarded = None
        #: the FMU's time [s]: the communication point of the next step (fmi2SetupExperiment's startTime, then
        #: the end of each step taken)
        self.time = 0.0
        #: closed ranges of parameters and inputs, name -> (min, max) with None for an open side;
        #: written as min/max into the modelDescription (fmi_xml.set_bounds)
        self.bounds = {}
        self._reals = None

    # ----------------------------------------------------------------------------- subclass interface
    def initialize(self):
        raise NotImplementedError

    def advance(self, current_time, step_size):
        raise NotImplementedError

    def save(self):
        raise NotImplementedError

    def restore(self, state):
        raise NotImplementedError

    def step_limit(self, step_size):
        """A reason to refuse a step of this size before any work ('' to accept)."""
        return ""

    def apply_start_values(self):
        """Set the parameters and inputs listed in resources/start_values.json (if the file is there) through
        their setters; a name that is not a parameter or an input, or a value of the wrong type, is a
        ValueError naming it (the FMU then fails to instantiate: its start values are not what it says)."""
        path = Path(self.resources) / START_VALUES if self.resources else None
        if path is None or not path.is_file():
            return
        by_name = {v.name: v for v in self.vars.values()}
        for name, value in json.loads(path.read_text()).items():
            var = by_name.get(name)
            if var is None or var.causality not in (Fmi2Causality.parameter, Fmi2Causality.input):
                raise ValueError(f"{START_VALUES}: {name!r} is not a parameter or input of this FMU")
            kind = next(k for k, cls in _TYPES.items() if isinstance(var, cls))
            ok = {"real": lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
                  "integer": lambda x: isinstance(x, int) and not isinstance(x, bool),
                  "boolean": lambda x: isinstance(x, bool), "string": lambda x: isinstance(x, str)}[kind]
            if not ok(value):
                raise ValueError(f"{START_VALUES}: {name} = {value!r} is not a finite {kind} value")
            var.setter(float(value) if kind == "real" else value)

    # ----------------------------------------------------------------------------- helpers
    def refuse(self, message):
        """Log at Error and raise FmiCallError (the wrapper answers fmi2Error)."""
        self.log(message, Fmi2Status.error)
        raise FmiCallError(message)

    def _require(self, call, *phases):
        if self.phase not in phases:
            self.refuse(f"{call} is not allowed when the FMU is {self.phase} "
                        f"(allowed: {', '.join(phases)})")

    def _variable(self, vr, kind):
        var = self.vars.get(vr)
        if var is None:
            self.refuse(f"unknown value reference {vr} (this FMU has 0 .. {len(self.vars) - 1})")
        if not isinstance(var, _TYPES[kind]):
            self.refuse(f"{var.name} (value reference {vr}) is not of type {kind.capitalize()}")
        return var

    def outputs_finite(self):
        """True if every Real output is known to be finite without reading the outputs one by one; False if
        that is not known (this default: `non_finite_outputs` then reads each).  Adapters whose outputs
        all read one set of arrays override it."""
        return False

    def non_finite_outputs(self):
        """Names and values of the Real outputs that are NaN or infinite."""
        if self.outputs_finite():
            return []
        values = ((name, float(getter())) for name, getter in self.real_table().outputs)
        return [f"{name} = {value!r}" for name, value in values if not math.isfinite(value)]

    def real_table(self):
        """The RealTable of this slave's variables (made on first use: every variable is registered by then)."""
        if self._reals is None:
            reals = {vr: var for vr, var in self.vars.items() if isinstance(var, Real)}
            settable = {}
            for vr, var in reals.items():
                if var.setter is not None and var.causality in (Fmi2Causality.parameter, Fmi2Causality.input):
                    is_input = var.causality == Fmi2Causality.input
                    lo, hi = self.bounds.get(var.name, (None, None)) if is_input else (None, None)
                    settable[vr] = Settable(var.setter, -LARGEST if lo is None else lo, LARGEST if hi is None else hi,
                                            var.getter if is_input else None)
            self._reals = RealTable({vr: var.getter for vr, var in reals.items()}, settable,
                                    {vr: entry for vr, entry in settable.items()
                                     if self.vars[vr].variability != Fmi2Variability.fixed},
                                    [(var.name, var.getter) for var in reals.values()
                                     if var.causality == Fmi2Causality.output])
        return self._reals

    def _out_of_bounds(self, var, value):
        """'' or why value is outside the closed range of var."""
        lo, hi = self.bounds.get(var.name, (None, None))
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return f"{var.name}: must be in [{'-inf' if lo is None else f'{lo:g}'}, " \
                   f"{'inf' if hi is None else f'{hi:g}'}], got {value!r}"
        return ""

    def suspects(self):
        """' (inputs and parameters of magnitude > SUSPECT_MAGNITUDE: name = value, ...)' or ''."""
        big = [f"{v.name} = {v.getter()!r}" for v in self.vars.values()
               if v.causality in (Fmi2Causality.input, Fmi2Causality.parameter) and isinstance(v, Real)
               and abs(v.getter()) > SUSPECT_MAGNITUDE]
        return f" (inputs and parameters of magnitude > {SUSPECT_MAGNITUDE:g}: {', '.join(big)})" if big else ""

    @staticmethod
    def _listing(bad):
        return f"non-finite output {', '.join(bad[:5])}{' ...' if len(bad) > 5 else ''}"

    # ----------------------------------------------------------------------------- FMI calls
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._require("fmi2SetupExperiment", "instantiated")
        if not math.isfinite(start_time):
            self.refuse(f"fmi2SetupExperiment: startTime must be finite, got {start_time!r}")
        self.time = float(start_time)

    def enter_initialization_mode(self):
        self._require("fmi2EnterInitializationMode", "instantiated")
        self.phase = "initialisation mode"

    def exit_initialization_mode(self):
        """Build the model from the parameters (Error naming a bad one), check the initial outputs."""
        self._require("fmi2ExitInitializationMode", "initialisation mode")
        for var in self.vars.values():
            why = var.causality == Fmi2Causality.parameter and self._out_of_bounds(var, var.getter())
            if why:
                self.refuse(f"invalid parameter {why}")
        try:
            self.initialize()
        except ValueError as exc:
            self.refuse(f"invalid parameter {exc}{self.suspects()}")
        bad = self.non_finite_outputs()
        if bad:
            self.refuse(f"initialisation: {self._listing(bad)}{self.suspects()}")
        self.phase = "stepping"

    def do_step(self, current_time, step_size):
        """One communication step: OK with finite outputs, or Discard at the last good state."""
        self._require("fmi2DoStep", "stepping")
        if not (math.isfinite(current_time) and math.isfinite(step_size) and step_size > 0.0):
            self.log(f"step at t={current_time!r} s refused: step size must be finite and > 0, got {step_size!r} s",
                     Fmi2Status.discard)
            return False
        if self.discarded and current_time == self.discarded[0] and step_size >= self.discarded[1]:
            self.refuse(f"fmi2DoStep at t={current_time:g} s, dt={step_size:g} s repeats the step discarded before "
                        f"with the same inputs and state; retry with a smaller step, other inputs or an earlier "
                        f"FMU state")
        limit = self._time_mismatch(current_time) or self.step_limit(step_size)
        if limit:
            self.log(f"step at t={current_time:g} s refused before integrating: {limit}", Fmi2Status.discard)
            self.discarded = current_time, step_size
            return False
        state = self.save()
        try:
            self.advance(current_time, step_size)
            bad = self.non_finite_outputs()
            if bad:
                raise ValueError(self._listing(bad))
        except self.step_errors as exc:
            self.restore(state)
            self.log(f"step at t={current_time:g} s, dt={step_size:g} s rejected: {exc}{self.suspects()}; "
                     f"the FMU stays at t={current_time:g} s (retry with a smaller step)", Fmi2Status.discard)
            self.discarded = current_time, step_size
            return False
        self.discarded = None
        self.time = current_time + step_size
        return True

    def _time_mismatch(self, current_time):
        """'' or why a step from `current_time` does not continue from the FMU's time."""
        if math.isclose(current_time, self.time, rel_tol=TIME_TOLERANCE, abs_tol=TIME_TOLERANCE):
            return ""
        return (f"currentCommunicationPoint = {current_time!r} s is not the FMU's time, {self.time!r} s (a step "
                f"starts at the start time, where the last step ended, or at the time of an FMU state set)")

    def terminate(self):
        self._require("fmi2Terminate", "stepping")
        self.phase = "terminated"

    def _get_fmu_state(self):
        self._require("fmi2GetFMUstate", "stepping", "terminated")
        return dict(phase=self.phase, time=self.time, model=self.save())

    def _set_fmu_state(self, state):
        self._require("fmi2SetFMUstate", "stepping", "terminated")
        if not (isinstance(state, dict) and state.keys() == {"phase", "time", "model"}):
            self.refuse("fmi2SetFMUstate: not a state of this FMU")
        self.restore(state["model"])
        self.phase, self.time = state["phase"], state["time"]
        self.discarded = None

    def _set(self, kind, vrs, values, check=None):
        """Set variables after the checks of the module doc; ``check(var, value)`` adds type checks."""
        for vr, value in zip(vrs, values):
            var = self._variable(vr, kind)
            if var.causality not in (Fmi2Causality.parameter, Fmi2Causality.input) or var.setter is None:
                self.refuse(f"{var.name} (causality {var.causality.name}) cannot be set; "
                            f"only parameters and inputs can")
            if var.variability == Fmi2Variability.fixed and self.phase not in _BEFORE_INITIALISATION:
                self.refuse(f"{var.name} is a fixed parameter: it can only be set before "
                            f"fmi2ExitInitializationMode (the FMU is {self.phase}; use fmi2Reset)")
            if check is not None:
                check(var, value)
            if var.causality == Fmi2Causality.input and value != var.getter():
                self.discarded = None
            var.setter(value)

    def _check_real(self, var, value):
        """Finite; an input also within its bounds (parameters: at fmi2ExitInitializationMode)."""
        if not math.isfinite(value):
            self.refuse(f"{var.name}: must be a finite number, got {value!r}")
        why = var.causality == Fmi2Causality.input and self._out_of_bounds(var, value)
        if why:
            self.refuse(why)

    def set_real(self, vrs, values):
        """Each value checked in one comparison (RealTable); from the first one that fails, the checks of
        `_set` take over: they refuse it with the Error naming it, the values before it are set."""
        table = self.real_table()
        allowed = table.settable if self.phase in _BEFORE_INITIALISATION else table.stepping
        vrs, values = list(vrs), list(values)
        for i, (vr, value) in enumerate(zip(vrs, values)):
            entry = allowed.get(vr) if isinstance(vr, int) else None
            try:
                good = entry is not None and entry.lower <= value <= entry.upper
            except TypeError:
                good = False
            if not good:
                return self._set("real", vrs[i:], values[i:], self._check_real)
            if self.discarded and entry.input_getter is not None and value != entry.input_getter():
                self.discarded = None
            entry.setter(value)

    def set_integer(self, vrs, values):
        self._set("integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set("string", vrs, values)

    def _get(self, kind, vrs, convert):
        return [convert(self._variable(vr, kind).getter()) for vr in vrs]

    def get_real(self, vrs):
        getters = self.real_table().getters
        try:
            return [float(getters[vr]()) for vr in vrs]
        except (KeyError, TypeError):             # not a Real value reference: `_get` refuses it, naming it
            return self._get("real", vrs, float)

    def get_integer(self, vrs):
        return self._get("integer", vrs, int)

    def get_boolean(self, vrs):
        return self._get("boolean", vrs, bool)

    def get_string(self, vrs):
        return self._get("string", vrs, str)
