"""One FMI 2.0 co-simulation FMU in fmpy behind the master's vector interface (`FmuSlave`), and
the coupling ports of the two FMUs.

The slave resolves its value references once and reuses its ctypes buffers (written and read through
numpy views of them: one fmi2SetReal and one fmi2GetReal per communication step); every call's
status is checked: Discard, Error and Fatal raise `CoSimulationError` naming the FMU, the
call, the time and the FMU's last log lines.  Instances still open when the host exits are freed then
(`atexit`): an instance left to the interpreter's teardown keeps the slave's objects alive past their
extension modules (CoolProp's nanobind reports them as leaked on stderr).
"""
import atexit
import ctypes
import shutil
import weakref

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2FMUstate, fmi2Real, fmi2ValueReference)

STATUS = ('OK', 'Warning', 'Discard', 'Error', 'Fatal', 'Pending')


class CoSimulationError(RuntimeError):
    """An FMU returned Discard, Error or Fatal: names the FMU, the call, the time and its log."""


def mechanism_ports(k):
    """Coupling inputs and outputs of the mechanism FMU for k directions."""
    return (['actuator_force'] + [f'actuator_force_tangent[{i}]' for i in range(k)]
            + ['actuator_force_dstroke', 'actuator_force_dvelocity']
            + [f'actuator_force_dstroke_tangent[{i}]' for i in range(k)]
            + [f'actuator_force_dvelocity_tangent[{i}]' for i in range(k)]
            + ['actuator_force_rate'] + [f'actuator_force_rate_tangent[{i}]' for i in range(k)],
            ['stroke', 'velocity'] + [f'stroke_tangent[{i}]' for i in range(k)]
            + [f'velocity_tangent[{i}]' for i in range(k)])


def hydraulic_ports(k):
    """Coupling inputs and outputs of the hydraulic FMU for k directions."""
    return (['stroke', 'velocity', 'valve_command'] + [f'stroke_tangent[{i}]' for i in range(k)]
            + [f'velocity_tangent[{i}]' for i in range(k)],
            ['force'] + [f'force_tangent[{i}]' for i in range(k)] + ['dforce_dstroke', 'dforce_dvelocity']
            + [f'dforce_dstroke_tangent[{i}]' for i in range(k)] + [f'dforce_dvelocity_tangent[{i}]' for i in range(k)])


class FmuSlave:
    """An FMI 2.0 CS FMU in fmpy: start values, then `set(inputs)`, `step(t, H)`, `get()` as arrays."""

    def __init__(self, path, name, inputs, outputs, start=None, monitors=(), directions=0):
        self.name, self.unzip, self.k = name, extract(path), directions
        md = read_model_description(self.unzip)
        self.variables = {v.name: v for v in md.modelVariables}
        missing = [n for n in [*inputs, *outputs, *monitors, *(start or {})] if n not in self.variables]
        if missing:
            raise KeyError(f"{name}: no variable {missing[0]!r} in {path}")
        self.log = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.component = self.fmu.component
        _OPEN.add(self)
        try:
            self._wire(inputs, outputs, monitors, start)
        except BaseException:
            close_all([self])                     # a slave that failed to start is freed, not left behind
            raise

    def _wire(self, inputs, outputs, monitors, start):
        """The value references and buffers of the coupling ports, then the start sequence."""
        self.t = 0.0
        self.n_in, self.n_out = len(inputs), len(outputs) + len(monitors)
        self._vr_in = self._refs(inputs)
        self._vr_out = self._refs([*outputs, *monitors])
        self._buf_in, self._buf_out = (fmi2Real * self.n_in)(), (fmi2Real * self.n_out)()
        self._in, self._out = (np.frombuffer(b, dtype=np.float64) for b in (self._buf_in, self._buf_out))
        self.n_coupling, self.monitors = len(outputs), list(monitors)
        self._start(start or {})

    def _start(self, values):
        """Experiment from t = 0, initialisation mode, start values."""
        self._call('fmi2SetupExperiment', False, 0.0, 0.0, False, 0.0)
        self._call('fmi2EnterInitializationMode')
        self.set_start(values)

    def reset(self, start):
        """fmi2Reset (FMI 2.0: as after fmi2Instantiate, every variable at its start value), then the start
        sequence with these start values."""
        self._call('fmi2Reset')
        self.t = 0.0
        self.log.clear()
        self._start(start)

    def _refs(self, names):
        return (fmi2ValueReference * len(names))(*[self.variables[n].valueReference for n in names])

    def _logger(self, env, instance, status, category, message):
        self.log.append(f"[{STATUS[status] if status < len(STATUS) else status}] {message.decode(errors='replace')}")

    def _call(self, function, *args):
        """The FMI function `function` of this instance (fmpy's `fmi2…` method, which raises on Discard,
        Error and Fatal): CoSimulationError with the status, the time and the FMU's last log lines."""
        try:
            return getattr(self.fmu, function)(self.component, *args)
        except FMICallException as err:
            status = STATUS[err.status] if 0 <= err.status < len(STATUS) else err.status
            log = '\n  '.join(self.log[-10:]) or '(empty)'
            raise CoSimulationError(f"FMU {self.name!r}: {function} returned {status} at t = {self.t:.6g} s; "
                                    f"FMU log:\n  {log}") from None

    def set_start(self, values):
        """Start values by variable type (Real, Integer, Boolean, String)."""
        for name, value in values.items():
            kind = self.variables[name].type
            vr = (fmi2ValueReference * 1)(self.variables[name].valueReference)
            if kind == 'Real':
                self._call('fmi2SetReal', vr, 1, (fmi2Real * 1)(value))
            elif kind in ('Integer', 'Boolean'):
                self._call(f'fmi2Set{kind}', vr, 1, (ctypes.c_int * 1)(int(value)))
            else:
                self._call('fmi2SetString', vr, 1, (ctypes.c_char_p * 1)(str(value).encode()))

    def exit_init(self):
        self._call('fmi2ExitInitializationMode')
        return self.get()

    def set(self, values):
        self._in[:] = values
        self._call('fmi2SetReal', self._vr_in, self.n_in, self._buf_in)

    def step(self, t, h):
        self.t = t
        self._call('fmi2DoStep', t, h, True)
        self.t = t + h

    def get(self):
        """Coupling outputs followed by the monitored ones."""
        self._call('fmi2GetReal', self._vr_out, self.n_out, self._buf_out)
        return self._out.copy()

    def substeps(self, step):
        """The mechanism FMU's substeps ⌈H/h⌉ of a communication step H (h: its parameter solver.step_size)."""
        from fmu_common.progress import step_count
        return step_count(step, self.read(['solver.step_size'])[0])

    def holding_force(self):
        """The mechanism FMU's [holding_force, holding_force_tangent[0..k-1]] (after initialisation)."""
        return self.read(['holding_force'] + [f'holding_force_tangent[{i}]' for i in range(self.k)])

    def set_holding_force(self, values):
        """The hydraulic FMU's inputs holding_force, holding_force_tangent[0..k-1] (before initialisation)."""
        names = ['holding_force'] + [f'holding_force_tangent[{i}]' for i in range(self.k)]
        self._call('fmi2SetReal', self._refs(names), len(names), (fmi2Real * len(names))(*values))

    def get_state(self):
        """A copy of the FMU's state (fmi2GetFMUstate); release it with `free_state`."""
        state = fmi2FMUstate()
        self._call('fmi2GetFMUstate', ctypes.byref(state))
        return state

    def set_state(self, state):
        self._call('fmi2SetFMUstate', state)

    def free_state(self, state):
        self._call('fmi2FreeFMUstate', ctypes.byref(state))

    def read(self, names):
        """Any real variables by name (after the run: responses)."""
        vr = self._refs(names)
        buf = (fmi2Real * len(names))()
        self._call('fmi2GetReal', vr, len(names), buf)
        return np.array(buf[:])

    def close(self, terminate=True):
        """Terminate (unless it failed) and free the instance.  The shared library stays loaded: pythonfmu's
        objects may outlive the instance in this interpreter, and unloading it under them crashes."""
        if terminate:
            self._call('fmi2Terminate')
        _OPEN.discard(self)
        self.fmu.fmi2FreeInstance(self.component)
        shutil.rmtree(self.unzip, ignore_errors=True)


#: the slaves whose instances are not freed yet (freed at host exit)
_OPEN = weakref.WeakSet()


def open_pair(hydraulic_fmu, mechanism_fmu, k, mechanism_start=None, hydraulic_start=None, monitors=()):
    """Both FMUs as FmuSlaves wired for k directions (the mechanism's sensitivities off if k = 0)."""
    mi, mo = mechanism_ports(k)
    hi, ho = hydraulic_ports(k)
    start = dict({'sensitivities': k > 0}, **(mechanism_start or {}))
    mechanism = FmuSlave(mechanism_fmu, 'mechanism', mi, mo, start, directions=k)
    try:
        return mechanism, FmuSlave(hydraulic_fmu, 'hydraulics', hi, ho, hydraulic_start, monitors, directions=k)
    except BaseException:
        close_all([mechanism])
        raise


def close_all(slaves):
    """Terminate and free every slave; one that cannot terminate (it failed) is freed all the same."""
    for slave in slaves:
        try:
            slave.close()
        except CoSimulationError:
            slave.close(terminate=False)


atexit.register(lambda: close_all(list(_OPEN)))
