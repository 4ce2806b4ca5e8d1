"""What both FMUs bundle (build.py puts this package into each FMU's resources/) and the engine, the circuit and
the driver share, without depending on one another:

* `fmu_boundary`: the FMI boundary of both adapters (`CheckedSlave`: call order, value checks, transactional
  steps, FMU state; `check_runtime`);
* `fmi_xml`: what pythonfmu does not write into the modelDescription (units, min/max, InitialUnknowns);
* `kernel_loader`: the numba kernel cache of flexmbs and hydraulics;
* `progress`: the step count of a run and its progress reports (the engine's runs and the co-simulation master).

Importing the package imports none of them.
"""
