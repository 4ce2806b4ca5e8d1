"""The public state of the mechanism that the driver's plots read (`MechanismStepper.deformed_bodies`):
node positions and element stresses of every flexible body, nodal and Craig–Bampton reduced.

The node positions are checked against the scene outputs' own implementation (`NodePosition`, through the
node's elastic coordinates).  Both the positions and the stresses (of `deformed_bodies` and of the
`element_stress` output) are checked against closed forms independent of the code under test: the static
Euler–Bernoulli cantilever under tip loads, clamped at x = 0, length L, with the section properties
written out here (rectangle b × h: A = b h, I_y = b h³/12; circular tube d, t: I = π(d⁴ − d_i⁴)/64,
J = 2 I, d_i = d − 2t).  Under a tip force F_z, an axial force F_x and a torque T_x:

    w(x) = F_z x² (3L − x) / (6 E I_y),   u(x) = F_x x / (E A)          (deflection, elongation)
    σ(x) = F_x / A + F_z (L − x) c / I_y,  c = h/2 or d/2              (largest fibre stress)
    τ = T_x (d/2) / J,   σ_eq = √(σ² + 3τ²)                            (torsion of the tube)

The cubic beam elements are exact at the nodes for nodal loads, and each element's peak is at its end
nearer the clamp (x_e = e L / n).  A reduced body keeps the tip as an interface node: its constraint
modes are the static load modes, so its static response is exact at every node too.
"""
import numpy as np
import pytest

from flexmbs.cosim import MechanismStepper
from flexmbs.outputs import ElementStress, NodePosition
from flexmbs.scene import load_scene
from test_reduction import reduced_data
from test_sensitivity import scene_data

E, NU, L, N_ELEMENTS = 210e9, 0.3, 1.2, 6
#: x of the mesh nodes: the defined nodes (clamp, tip), then the member's intermediate nodes in order
X_NODES = np.r_[0.0, L, np.arange(1, N_ELEMENTS) * L / N_ELEMENTS]
#: x of each element's end nearer the clamp (elements follow the member from the clamp)
X_ELEMENTS = np.arange(N_ELEMENTS) * L / N_ELEMENTS
RECTANGLE = {'kind': 'rectangle', 'b': 0.02, 'h': 0.04}
TUBE = {'kind': 'tube', 'd': 0.05, 't': 0.004}


@pytest.mark.parametrize('reduced', [False, True], ids=['nodal', 'reduced'])
def test_deformed_bodies_match_the_node_position_outputs(reduced):
    scene = load_scene(reduced_data('flexible_pendulum') if reduced else scene_data('flexible_pendulum'))
    mechanism = MechanismStepper(scene, seeds=np.zeros((0, len(scene.design))))
    mechanism.do_step(0.0, 0.05)
    xyz, elements, _ = mechanism.deformed_bodies()['beam']
    body = next(b for b in mechanism.built.system.bodies if b.name == 'beam')
    stepper, built = mechanism.stepper, mechanism.built
    nodes = [n for n in range(len(body.mesh.nodes)) if not reduced or n in (0, 1)]   # reduced: interface nodes
    for node in nodes:
        np.testing.assert_allclose(xyz[node], NodePosition('n', body, node).values(stepper, built), rtol=0, atol=1e-14)
    assert np.linalg.norm(NodePosition('n', body, 1).displacement(stepper.q)) > 1e-6   # the check sees u
    np.testing.assert_array_equal(elements, body.mesh.elements)


def cantilever(section, force, torque, reduced):
    """A beam along x clamped to the ground at x = 0 (a fixed joint at its reference node), without gravity,
    under a constant tip force and torque, started at its static equilibrium."""
    constant = [{'type': 'constant', 'value': v} for v in (*force, *torque)]
    beam = {'type': 'flexible', 'nodes': [[0.0, 0.0, 0.0], [L, 0.0, 0.0]],
            'members': [{'from': 0, 'to': 1, 'elements': N_ELEMENTS, 'section': 'beam', 'material': 'steel',
                         'orientation': [0.0, 1.0, 0.0]}]}
    if reduced:
        beam['reduction'] = {'method': 'craig_bampton', 'modes': 4}
    driven = 'h' if section['kind'] == 'rectangle' else 'd'        # a design variable (the stepper needs one)
    value = section[driven]
    return {
        'scene': {'name': 'cantilever', 'gravity': [0.0, 0.0, 0.0]},
        'solver': {'step_size': 1e-3, 'end_time': 0.01, 'start': 'static', 'newton_tol': 1e-12},
        'materials': {'steel': {'E': E, 'nu': NU, 'rho': 7850.0}},
        'sections': {'beam': {k: v for k, v in section.items() if k != driven}},
        'design': [{'name': driven, 'section': 'beam', 'dimension': driven, 'lower': 0.5 * value,
                    'upper': 2.0 * value, 'start': value}],
        'bodies': {'beam': beam},
        'joints': [{'name': 'clamp', 'type': 'fixed', 'body1': 'ground', 'body2': 'beam', 'point': [0.0, 0.0, 0.0]}],
        'forces': [{'name': 'tip_force', 'type': 'point', 'body': 'beam', 'point': [L, 0.0, 0.0],
                    'force': constant[:3]},
                   {'name': 'tip_torque', 'type': 'torque', 'body': 'beam', 'point': [L, 0.0, 0.0],
                    'torque': constant[3:]}],
        'outputs': [{'type': 'element_stress', 'body': 'beam'}],
    }


def rectangle_reference(fx, fz):
    """Node positions and element peak stresses of the rectangular cantilever (module docstring)."""
    b, h = RECTANGLE['b'], RECTANGLE['h']
    area, iy = b * h, b * h ** 3 / 12.0
    x = X_NODES
    positions = np.column_stack([x + fx * x / (E * area), 0.0 * x, fz * x ** 2 * (3 * L - x) / (6 * E * iy)])
    stress = fx / area + fz * (L - X_ELEMENTS) * (h / 2) / iy
    return positions, stress


def tube_reference(fz, tx):
    """Node positions and element peak equivalent stresses of the tube cantilever (module docstring)."""
    d, t = TUBE['d'], TUBE['t']
    inertia = np.pi * (d ** 4 - (d - 2 * t) ** 4) / 64.0
    x = X_NODES
    positions = np.column_stack([x, 0.0 * x, fz * x ** 2 * (3 * L - x) / (6 * E * inertia)])
    sigma, tau = fz * (L - X_ELEMENTS) * (d / 2) / inertia, tx * (d / 2) / (2 * inertia)
    return positions, np.sqrt(sigma ** 2 + 3 * tau ** 2)


@pytest.mark.parametrize('reduced', [False, True], ids=['nodal', 'reduced'])
@pytest.mark.parametrize('case', ['rectangle: tip and axial force', 'tube: tip force and torque'])
def test_stresses_and_positions_of_a_cantilever_match_euler_bernoulli(case, reduced):
    if case.startswith('rectangle'):
        section, force, torque = RECTANGLE, (5e4, 0.0, 800.0), (0.0, 0.0, 0.0)
        positions, stress = rectangle_reference(force[0], force[2])
    else:
        section, force, torque = TUBE, (0.0, 0.0, 600.0), (400.0, 0.0, 0.0)
        positions, stress = tube_reference(force[2], torque[0])
    mechanism = MechanismStepper(load_scene(cantilever(section, force, torque, reduced)), seeds=np.zeros((0, 1)))
    xyz, _, peak = mechanism.deformed_bodies()['beam']
    body = next(b for b in mechanism.built.system.bodies if b.name == 'beam')
    output = ElementStress('s', body).values(mechanism.stepper, mechanism.built)
    assert stress.min() > 1e7                                   # stresses of the size the limits are set for
    np.testing.assert_allclose(peak, stress, rtol=1e-10)
    np.testing.assert_allclose(output, stress, rtol=1e-10)
    np.testing.assert_allclose(xyz, positions, rtol=0, atol=1e-12 * L)
    assert xyz[1, 2] > 1e-3                                      # the check sees the deflection
