"""Physical parameters of the electro-hydraulic actuator (Table 2 of the paper, SI units)."""
import dataclasses
import math

import numpy as np

from ehas_plant import model
from ehas_plant.errors import PlantError

VALVE_DYNAMICS = {'static': model.VALVE_STATIC, 'first_order': model.VALVE_FIRST_ORDER,
                  'second_order': model.VALVE_SECOND_ORDER}
INTEGRATORS = {'rk4': model.INTEGRATOR_RK4, 'euler': model.INTEGRATOR_EULER}
#: Pseudo-parameter scaling every friction force of the LuGre model together (uncertainty sets,
#: identification): it multiplies the fields of ``FRICTION_FIELDS``.
FRICTION_SCALE = 'friction_scale'
FRICTION_FIELDS = ('static_friction', 'coulomb_friction', 'viscous_friction')


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """What a plant parameter is and which values it accepts.

    ``minimum``/``maximum`` bound a numeric value (``exclusive_minimum``: the minimum itself is
    not allowed); ``choices`` lists the allowed strings of a text parameter. ``read_only``
    parameters fix the state's meaning (geometry, valve state set) and cannot change while a
    simulation runs.
    """

    name: str
    description: str
    unit: str
    default: object
    minimum: float = -math.inf
    maximum: float = math.inf
    exclusive_minimum: bool = False
    read_only: bool = False
    choices: tuple = ()

    def check(self, value):
        """Raise :class:`PlantError` unless ``value`` is allowed for this parameter."""
        if self.choices:
            if value not in self.choices:
                raise PlantError(f'{self.name} = {value!r} is not allowed; choose one of '
                                 f'{list(self.choices)}')
            return
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise PlantError(f'{self.name} = {value!r} must be a real number ({self.unit})')
        low_ok = value > self.minimum if self.exclusive_minimum else value >= self.minimum
        if not (math.isfinite(value) and low_ok and value <= self.maximum):
            low = '(' if self.exclusive_minimum else '['
            raise PlantError(f'{self.name} = {value!r} {self.unit} is outside the allowed range '
                             f'{low}{self.minimum:g}, {self.maximum:g}]')


def _field(default, description, unit, minimum=-math.inf, maximum=math.inf,
           exclusive_minimum=False, read_only=False, choices=()):
    return dataclasses.field(default=default, metadata=dict(
        description=description, unit=unit, minimum=minimum, maximum=maximum,
        exclusive_minimum=exclusive_minimum, read_only=read_only, choices=choices))


@dataclasses.dataclass(frozen=True)
class PlantParameters:
    """Electro-hydraulic actuator parameters, validated on construction (raises PlantError).

    Defaults are Table 2 of Wonohadidjojo et al. 2013 plus the modelling choices documented in
    docs/model.md (dead volume, orifice gain, laminar transition, end stops, valve dynamics).
    """

    supply_pressure: float = _field(0.7e7, 'supply pressure P_S', 'Pa', 0.0, 1e8, True)
    return_pressure: float = _field(0.0, 'return (tank) pressure P_R', 'Pa', 0.0, 1e7)
    piston_area: float = _field(2.97e-3, 'piston (ram) area A_p, equal on both sides', 'm^2',
                                0.0, 1.0, True, read_only=True)
    stroke: float = _field(0.3, 'total piston stroke L; position runs from 0 to L', 'm',
                           0.0, 10.0, True, read_only=True)
    dead_volume: float = _field(1.0e-4, 'oil volume per chamber at zero chamber length (lines, '
                                'valve ports, end caps)', 'm^3', 0.0, 1.0, True, read_only=True)
    mass: float = _field(18.0, 'total moving mass of piston and load m', 'kg', 0.0, 1e6, True)
    bulk_modulus: float = _field(1e9, 'effective bulk modulus beta_e', 'Pa', 0.0, 1e11, True)
    fluid_density: float = _field(850.0, 'fluid mass density rho', 'kg/m^3', 0.0, 3000.0, True)
    discharge_coefficient: float = _field(0.6, 'orifice discharge coefficient C_d', '1',
                                          0.0, 1.0, True)
    area_gradient: float = _field(0.02, 'spool valve area gradient W', 'm', 0.0, 10.0, True)
    flow_gain: float = _field(0.0, 'orifice flow gain K of eqs 21-27; 0 uses '
                              'C_d*W*sqrt(2/rho) (Table 2 K_f = 1.42e-5 taken literally caps '
                              'the piston at about 1.4 mm/s)', 'm^2/(s*sqrt(Pa))', 0.0, 1.0)
    total_leakage_coefficient: float = _field(2e-14, 'cross-piston leakage coefficient C_t',
                                              'm^3/(s*Pa)', 0.0, 1e-6)
    valve_gain: float = _field(1.27e-5, 'servo valve spool position gain k_v', 'm/V',
                               0.0, 1.0, True)
    max_command_voltage: float = _field(10.0, 'valve command saturation |u| <= u_max', 'V',
                                        0.0, 1000.0, True)
    leakage_opening: float = _field(8e-5, 'equivalent null leakage opening X_0', 'm',
                                    0.0, 0.1, True)
    leakage_coefficient: float = _field(0.3, 'leakage coefficient k_f (all four k of eqs '
                                        '22-26)', '1', 0.0, 1e3)
    static_friction: float = _field(300.0, 'static (breakaway) friction F_s', 'N', 0.0, 1e7)
    coulomb_friction: float = _field(230.0, 'Coulomb friction F_c', 'N', 0.0, 1e7, True)
    bristle_stiffness: float = _field(14e5, 'LuGre bristle stiffness sigma_0 (0 removes the '
                                      'bristle force)', 'N/m', 0.0, 1e12)
    bristle_damping: float = _field(340.0, 'LuGre bristle damping sigma_1', 'N*s/m', 0.0, 1e9)
    viscous_friction: float = _field(70.0, 'viscous friction sigma_2', 'N*s/m', 0.0, 1e9)
    stribeck_velocity: float = _field(0.05, 'Stribeck velocity v_s', 'm/s', 0.0, 100.0, True)
    laminar_transition_pressure: float = _field(1e5, 'orifice pressure drop below which the '
                                                'flow is laminar-regularised', 'Pa',
                                                0.0, 1e7, True)
    end_stop_stiffness: float = _field(1e8, 'end-stop contact stiffness', 'N/m', 0.0, 1e12, True)
    end_stop_damping: float = _field(4e4, 'end-stop contact damping', 'N*s/m', 0.0, 1e10)
    valve_dynamics: str = _field('static', "spool model: 'static' X_v = k_v u (eq 12), "
                                 "'first_order' (eq 9) or 'second_order' (eq 10)", '',
                                 read_only=True, choices=tuple(VALVE_DYNAMICS))
    valve_time_constant: float = _field(1.6e-3, 'spool time constant tau_v (first_order)', 's',
                                        0.0, 10.0, True)
    valve_natural_frequency: float = _field(628.0, 'spool natural frequency omega_v '
                                            '(second_order)', 'rad/s', 0.0, 1e5, True)
    valve_damping_ratio: float = _field(0.7, 'spool damping ratio DR_v (second_order)', '1',
                                        0.0, 100.0)
    loop_delay: float = _field(0.0, 'transport delay from the sample a command is computed '
                               'from to the valve (sampling, computation, bus, driver), '
                               'rounded to the substep control_period / n_substeps; 0 is the '
                               "paper's ideal loop", 's', 0.0, 1.0)
    integrator: str = _field('rk4', "fixed-step integrator of each substep: 'rk4' (classical "
                             "Runge-Kutta, validated in docs/model.md) or 'euler' (explicit "
                             "Euler, for reproducing coarse fixed-step simulations)", '',
                             choices=tuple(INTEGRATORS))

    def __post_init__(self):
        for spec in self.specs().values():
            spec.check(getattr(self, spec.name))
        if self.return_pressure >= self.supply_pressure:
            raise PlantError(f'return_pressure = {self.return_pressure!r} Pa must be below '
                             f'supply_pressure = {self.supply_pressure!r} Pa')
        if self.laminar_transition_pressure >= 0.5 * (self.supply_pressure - self.return_pressure):
            raise PlantError(
                f'laminar_transition_pressure = {self.laminar_transition_pressure!r} Pa must be '
                f'below half the supply-return difference, '
                f'{0.5 * (self.supply_pressure - self.return_pressure):g} Pa, so that the null '
                f'operating point is on the turbulent branch')

    @classmethod
    def specs(cls):
        """Specification of every field.

        Returns
        -------
        dict of str to ParameterSpec
            Field name to its description, unit (SI), default, allowed range or choices and
            whether it is read-only at run time, in declaration order.
        """
        return {f.name: ParameterSpec(name=f.name, default=f.default, **f.metadata)
                for f in dataclasses.fields(cls)}

    def replace(self, **changes):
        """Validated copy with ``changes`` applied (raises PlantError on an unknown name)."""
        unknown = sorted(set(changes) - set(self.specs()))
        if unknown:
            raise PlantError(f'unknown plant parameter(s) {unknown}; known: {list(self.specs())}')
        return dataclasses.replace(self, **changes)

    @property
    def orifice_gain(self):
        """Effective orifice gain K of eqs 21-27, m^2/(s*sqrt(Pa))."""
        if self.flow_gain > 0.0:
            return self.flow_gain
        return (self.discharge_coefficient * self.area_gradient
                * math.sqrt(2.0 / self.fluid_density))

    @property
    def total_volume(self):
        """Total oil volume of both chambers ``A_p L + 2 V_dead`` (the model's V_t), m^3."""
        return self.piston_area * self.stroke + 2.0 * self.dead_volume

    def to_vector(self):
        """Parameter vector for the kernels of :mod:`ehas_plant.model` (float64, ``N_PARAMS``).

        Derived constants (orifice gain, 1/m, the laminar-transition polynomial, the
        valve dynamics coefficients) are computed here so the kernels do not.
        """
        p = np.empty(model.N_PARAMS)
        transition = self.laminar_transition_pressure
        root_transition = math.sqrt(transition)
        p[model.P_SUPPLY_PRESSURE] = self.supply_pressure
        p[model.P_RETURN_PRESSURE] = self.return_pressure
        p[model.P_PISTON_AREA] = self.piston_area
        p[model.P_STROKE] = self.stroke
        p[model.P_INVERSE_MASS] = 1.0 / self.mass
        p[model.P_BULK_MODULUS] = self.bulk_modulus
        p[model.P_DEAD_VOLUME] = self.dead_volume
        p[model.P_CROSS_PORT_LEAKAGE] = self.total_leakage_coefficient
        p[model.P_ORIFICE_GAIN] = self.orifice_gain
        p[model.P_LEAKAGE_OPENING] = self.leakage_opening
        p[model.P_LEAKAGE_COEFFICIENT] = self.leakage_coefficient
        p[model.P_VALVE_GAIN] = self.valve_gain
        p[model.P_MAX_COMMAND_VOLTAGE] = self.max_command_voltage
        p[model.P_BRISTLE_STIFFNESS] = self.bristle_stiffness
        p[model.P_BRISTLE_DAMPING] = self.bristle_damping
        p[model.P_VISCOUS_FRICTION] = self.viscous_friction
        p[model.P_COULOMB_FRICTION] = self.coulomb_friction
        p[model.P_STRIBECK_DROP] = self.static_friction - self.coulomb_friction
        p[model.P_INVERSE_STRIBECK_VELOCITY_SQUARED] = 1.0 / self.stribeck_velocity ** 2
        p[model.P_LAMINAR_TRANSITION_PRESSURE] = transition
        p[model.P_LAMINAR_LINEAR] = 1.25 / root_transition
        p[model.P_LAMINAR_CUBIC] = 0.25 / (root_transition * transition * transition)
        p[model.P_END_STOP_STIFFNESS] = self.end_stop_stiffness
        p[model.P_END_STOP_DAMPING] = self.end_stop_damping
        p[model.P_VALVE_MODE] = VALVE_DYNAMICS[self.valve_dynamics]
        p[model.P_VALVE_INVERSE_TIME_CONSTANT] = 1.0 / self.valve_time_constant
        p[model.P_VALVE_NATURAL_FREQUENCY_SQUARED] = self.valve_natural_frequency ** 2
        p[model.P_VALVE_TWO_ZETA_OMEGA] = (2.0 * self.valve_damping_ratio
                                           * self.valve_natural_frequency)
        p[model.P_INTEGRATOR] = INTEGRATORS[self.integrator]
        p[model.P_LOOP_DELAY] = self.loop_delay
        return p
