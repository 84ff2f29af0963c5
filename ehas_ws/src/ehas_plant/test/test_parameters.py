"""PlantParameters: Table 2 defaults, validation, specs, parameter vector."""
import dataclasses
import math

import numpy as np
import pytest

from ehas_plant import model
from ehas_plant.errors import PlantError
from ehas_plant.parameters import PlantParameters


def test_defaults_are_table_2_in_si():
    p = PlantParameters()
    assert (p.supply_pressure, p.return_pressure, p.piston_area, p.stroke, p.mass) == (
        0.7e7, 0.0, 2.97e-3, 0.3, 18.0)
    assert (p.bulk_modulus, p.fluid_density, p.discharge_coefficient) == (1e9, 850.0, 0.6)
    assert (p.total_leakage_coefficient, p.area_gradient, p.valve_gain) == (2e-14, 0.02, 1.27e-5)
    assert (p.leakage_opening, p.leakage_coefficient) == (8e-5, 0.3)
    assert (p.static_friction, p.coulomb_friction, p.bristle_stiffness) == (300.0, 230.0, 14e5)
    assert (p.bristle_damping, p.viscous_friction, p.stribeck_velocity) == (340.0, 70.0, 0.05)


def test_orifice_gain_defaults_to_cd_w_sqrt_2_over_rho_and_can_be_set():
    p = PlantParameters()
    assert p.orifice_gain == pytest.approx(0.6 * 0.02 * math.sqrt(2.0 / 850.0), rel=1e-15)
    assert p.orifice_gain == pytest.approx(5.82e-4, rel=1e-3)
    assert p.replace(flow_gain=1.42e-5).orifice_gain == 1.42e-5
    assert p.to_vector()[model.P_ORIFICE_GAIN] == p.orifice_gain


def test_total_volume_includes_dead_volume():
    p = PlantParameters()
    assert p.total_volume == pytest.approx(2.97e-3 * 0.3 + 2e-4, rel=1e-15)


def test_to_vector_layout_and_derived_constants():
    p = PlantParameters(leakage_opening=235e-5, valve_dynamics='second_order')
    v = p.to_vector()
    assert v.shape == (model.N_PARAMS,) and v.dtype == np.float64
    assert v[model.P_LEAKAGE_OPENING] == 235e-5
    assert v[model.P_INVERSE_MASS] == 1.0 / 18.0
    assert v[model.P_STRIBECK_DROP] == 70.0
    assert v[model.P_VALVE_MODE] == model.VALVE_SECOND_ORDER
    assert v[model.P_VALVE_TWO_ZETA_OMEGA] == 2.0 * 0.7 * 628.0
    # The laminar polynomial meets sqrt with equal value and slope at the transition.
    transition = p.laminar_transition_pressure
    poly = transition * (v[model.P_LAMINAR_LINEAR] - v[model.P_LAMINAR_CUBIC] * transition ** 2)
    slope = v[model.P_LAMINAR_LINEAR] - 3.0 * v[model.P_LAMINAR_CUBIC] * transition ** 2
    assert poly == pytest.approx(math.sqrt(transition), rel=1e-14)
    assert slope == pytest.approx(0.5 / math.sqrt(transition), rel=1e-14)


def test_frozen_and_replace_validates():
    p = PlantParameters()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass = 1.0
    assert p.replace(mass=20.0).mass == 20.0 and p.mass == 18.0
    with pytest.raises(PlantError, match='unknown plant parameter'):
        p.replace(masss=20.0)


@pytest.mark.parametrize('name, value, fragment', [
    ('mass', 0.0, r'mass = 0.0 kg is outside the allowed range \(0, '),
    ('mass', -1.0, 'mass = -1.0'),
    ('supply_pressure', math.nan, 'supply_pressure = nan'),
    ('bulk_modulus', math.inf, 'bulk_modulus = inf'),
    ('leakage_opening', 0.2, r'leakage_opening = 0.2 m is outside the allowed range \(0, 0.1\]'),
    ('stribeck_velocity', 0.0, 'stribeck_velocity'),
    ('bristle_stiffness', -1.0, 'bristle_stiffness = -1.0 N/m'),
    ('valve_dynamics', 'third_order', "valve_dynamics = 'third_order' is not allowed"),
    ('mass', '18', "mass = '18' must be a real number"),
    ('mass', True, 'mass = True must be a real number'),
    ('return_pressure', 0.7e7, 'return_pressure = 7000000.0 Pa must be below supply_pressure'),
    ('laminar_transition_pressure', 4e6, 'laminar_transition_pressure = 4000000.0 Pa'),
])
def test_invalid_parameters_raise_plant_error_naming_setting_and_value(name, value, fragment):
    with pytest.raises(PlantError, match=fragment):
        PlantParameters(**{name: value})


def test_plant_error_is_a_value_error():
    assert issubclass(PlantError, ValueError)


def test_specs_describe_every_field():
    specs = PlantParameters.specs()
    assert list(specs) == [f.name for f in dataclasses.fields(PlantParameters)]
    for name, spec in specs.items():
        assert spec.name == name and spec.description
        assert spec.default == getattr(PlantParameters(), name)
        if not spec.choices:
            assert spec.unit and spec.minimum <= spec.default <= spec.maximum
    assert {n for n, s in specs.items() if s.read_only} == {
        'piston_area', 'stroke', 'dead_volume', 'valve_dynamics'}
    assert specs['valve_dynamics'].choices == ('static', 'first_order', 'second_order')
    assert specs['mass'].exclusive_minimum and not specs['return_pressure'].exclusive_minimum
