"""Python wrappers around the plant kernels: one plant (`Plant`) or a batch (`PlantBatch`)."""
import math

import numpy as np

from ehas_plant import model
from ehas_plant.errors import PlantError, check_number
from ehas_plant.parameters import PlantParameters


def _check_stepping(control_period, n_substeps):
    control_period = check_number('control_period', control_period, 's')
    n_substeps = check_number('n_substeps', n_substeps, 'RK4 steps per period', integer=True)
    if control_period <= 0.0:
        raise PlantError(f'control_period = {control_period!r} s is not allowed; use > 0 s')
    if n_substeps < 1:
        raise PlantError(f'n_substeps = {n_substeps!r} is not allowed; use an integer >= 1')
    return control_period, n_substeps


def _check_position(position, params):
    if not (math.isfinite(position) and 0.0 <= position <= params.stroke):
        raise PlantError(f'position = {position!r} m is outside the stroke [0, {params.stroke:g}]')
    return float(position)


class Plant:
    """One electro-hydraulic actuator stepped with fixed RK4 substeps per control period.

    Parameters
    ----------
    params : PlantParameters
        Physical parameters.
    control_period : float
        Period over which each command and load are held, s.
    n_substeps : int
        RK4 steps per period (default ``model.DEFAULT_SUBSTEPS``, chosen for 1 ms periods).
    """

    def __init__(self, params=None, control_period=1e-3, n_substeps=model.DEFAULT_SUBSTEPS):
        self._params = PlantParameters() if params is None else params
        if not isinstance(self._params, PlantParameters):
            raise PlantError(f'params = {params!r} must be a PlantParameters')
        self.control_period, self.n_substeps = _check_stepping(control_period, n_substeps)
        self._pvec = self._params.to_vector()
        self._state = np.empty(model.N_STATES)
        self._out = np.empty(model.N_OUTPUTS)
        self._last_command = 0.0
        self._last_load = 0.0
        self.reset()

    @property
    def params(self):
        """Current parameters."""
        return self._params

    @params.setter
    def params(self, params):
        """Swap parameters between steps; read-only fields (geometry, valve model) are fixed."""
        if not isinstance(params, PlantParameters):
            raise PlantError(f'params = {params!r} must be a PlantParameters')
        for name, spec in PlantParameters.specs().items():
            if spec.read_only and getattr(params, name) != getattr(self._params, name):
                old, new = getattr(self._params, name), getattr(params, name)
                raise PlantError(f'{name} is read-only while the plant runs ({old!r} -> {new!r}); '
                                 f'create a new Plant instead')
        self._params = params
        self._pvec = params.to_vector()

    @property
    def pvec(self):
        """Parameter vector passed to the kernels (a copy)."""
        return self._pvec.copy()

    @property
    def state(self):
        """State vector (a copy), indices ``model.POSITION`` ... ``model.SPOOL_VELOCITY``."""
        return self._state.copy()

    @state.setter
    def state(self, state):
        """Replace the state (e.g. to restore a snapshot); must be ``N_STATES`` finite values."""
        state = np.asarray(state, dtype=float)
        if state.shape != (model.N_STATES,) or not np.all(np.isfinite(state)):
            raise PlantError(f'state = {state!r} must be {model.N_STATES} finite values '
                             f'{list(model.STATE_NAMES)}')
        self._state[:] = state

    def reset(self, position=None):
        """Rest at ``position`` (m, default mid-stroke) in null-pressure equilibrium; time 0."""
        position = 0.5 * self._params.stroke if position is None else position
        model.set_initial_state(self._state, self._pvec, _check_position(position, self._params))
        self.time = 0.0
        self._steps = 0
        self._last_command = 0.0
        self._last_load = 0.0
        return self.state

    def step(self, command_voltage, load_force=0.0):
        """Hold ``command_voltage`` (V) and ``load_force`` (N) for one control period.

        Returns
        -------
        ndarray
            State at the end of the period (a copy).
        """
        if not (math.isfinite(command_voltage) and math.isfinite(load_force)):
            raise PlantError(f'command_voltage = {command_voltage!r} V and load_force = '
                             f'{load_force!r} N must be finite')
        model.advance(self._state, self._pvec, float(command_voltage), float(load_force),
                      self.control_period, self.n_substeps)
        if not np.all(np.isfinite(self._state)):
            raise PlantError(f'the integration diverged at t = {self.time:g} s with '
                             f'n_substeps = {self.n_substeps}; use more substeps')
        self._steps += 1
        # Counting steps avoids the drift of summing control periods.
        self.time = self._steps * self.control_period
        self._last_command = float(command_voltage)
        self._last_load = float(load_force)
        return self.state

    def outputs(self, command_voltage=None, load_force=None):
        """Algebraic outputs at the current state, name -> value (SI; see ``model.OUTPUT_NAMES``).

        The command and load default to those of the last step.
        """
        command = self._last_command if command_voltage is None else float(command_voltage)
        load = self._last_load if load_force is None else float(load_force)
        model.outputs(self._state, self._pvec, command, load, self._out)
        return dict(zip(model.OUTPUT_NAMES, self._out.tolist()))


class PlantBatch:
    """B independent plants (each with its own parameters) stepped together.

    Equal, bit for bit, to stepping B :class:`Plant` objects one at a time.

    Parameters
    ----------
    params : sequence of PlantParameters
        One entry per plant.
    control_period : float
        Period, s.
    n_substeps : int
        RK4 steps per period.
    """

    def __init__(self, params, control_period=1e-3, n_substeps=model.DEFAULT_SUBSTEPS):
        params = tuple(params)
        if not params or not all(isinstance(p, PlantParameters) for p in params):
            raise PlantError('params must be a non-empty sequence of PlantParameters')
        self.params = params
        self.control_period, self.n_substeps = _check_stepping(control_period, n_substeps)
        self.pvecs = np.stack([p.to_vector() for p in params])
        self.states = np.empty((len(params), model.N_STATES))
        self.reset()

    def __len__(self):
        return len(self.params)

    def reset(self, positions=None):
        """Every plant at rest at its position (m; default mid-stroke); time 0."""
        if positions is None:
            positions = [0.5 * p.stroke for p in self.params]
        positions = np.broadcast_to(np.asarray(positions, dtype=float), (len(self),))
        for i, (params, position) in enumerate(zip(self.params, positions)):
            model.set_initial_state(self.states[i], self.pvecs[i],
                                    _check_position(position, params))
        self.time = 0.0
        self._steps = 0
        return self.states.copy()

    def step(self, command_voltages, load_forces=0.0):
        """Hold per-plant commands (V) and loads (N) for one period; returns the states (copy)."""
        commands = np.ascontiguousarray(np.broadcast_to(
            np.asarray(command_voltages, dtype=float), (len(self),)))
        loads = np.ascontiguousarray(np.broadcast_to(
            np.asarray(load_forces, dtype=float), (len(self),)))
        if not (np.all(np.isfinite(commands)) and np.all(np.isfinite(loads))):
            raise PlantError('command_voltages and load_forces must be finite')
        model.advance_batch(self.states, self.pvecs, commands, loads, self.control_period,
                            self.n_substeps)
        if not np.all(np.isfinite(self.states)):
            raise PlantError(f'the integration diverged at t = {self.time:g} s with '
                             f'n_substeps = {self.n_substeps}; use more substeps')
        self._steps += 1
        self.time = self._steps * self.control_period
        return self.states.copy()
