"""Particle swarm optimisers of the paper (section 4) with an ask/tell interface.

Two algorithms share one search-space model and one checkpoint format:

* :class:`AcceleratedPSO` (default, paper eq 33 and 35, after Yang 2010):
  ``x <- (1 - beta) x + beta g* + alpha_t eps``, ``eps ~ N(0, 1)`` per particle and dimension,
  ``alpha_t = alpha0 gamma^t``.
* :class:`StandardPSO` (paper eqs 30-32 in the Kennedy-Eberhart form with the Shi-Eberhart
  inertia weight): ``v <- w v + c1 r1 (x* - x) + c2 r2 (g* - x)``, ``x <- x + v``. The paper's
  eq 30 prints ``g* - x^{t+1}`` and ``x_i - x_i^t``; those are typos for ``g* - x^t`` and
  ``x_i* - x_i^t`` (the pseudo code of its Fig. 12 and its reference [14] use personal bests).

Both search a normalised box: every coordinate is mapped to ``u`` in [0, 1] (logarithmically by
default, linearly as an option), so ``alpha`` is measured in widths of the search domain and
``beta`` is a fraction of the way to ``g*``: the paper's advice to relate alpha and beta to the
scale of the domain, applied once for all coordinates. The optimisers minimise; ``+inf`` is an
allowed fitness (failed episode) and never becomes the global best.
"""
import abc
import dataclasses
import math

import numpy as np

from ehas_pso_tuner.errors import TunerError, check_choice, check_integer, check_real

ALGORITHMS = ('apso', 'pso')
SPACES = ('log', 'linear')
BOUNDARY_MODES = ('clip', 'reflect')

#: Largest speed of a standard-PSO particle, in domain widths per iteration. One width is the
#: usual v_max = x_max choice (Eberhart and Shi 2000): it stops the first iterations from
#: throwing particles far outside the box while leaving every point of the box reachable.
MAX_SPEED = 1.0


@dataclasses.dataclass(frozen=True)
class SwarmSettings:
    """Settings of a swarm optimiser, validated on construction.

    Attributes
    ----------
    algorithm : str
        ``'apso'`` (accelerated PSO, the paper's choice) or ``'pso'`` (standard PSO).
    n_particles : int
        Particles per iteration (paper: 25).
    n_iterations : int
        Swarm evaluations in a run, the initial swarm included, so a run evaluates exactly
        ``n_particles * n_iterations`` points (paper: 500).
    beta : float
        APSO attraction to the global best, fraction of the distance per iteration, (0, 1]
        (paper: 0.5).
    alpha0 : float
        APSO initial randomness, standard deviation in widths of the normalised domain, (0, 1]
        (paper: 0.2).
    gamma : float
        APSO decay of the randomness per iteration, ``alpha_t = alpha0 * gamma**t``, (0, 1]
        (paper: 0.95).
    inertia : float
        Standard PSO inertia weight ``w``, [0, 1). Default 0.7298 with ``cognitive = social =
        1.49618``: the Clerc-Kennedy constriction values, which converge without velocity
        explosion (the paper's ``alpha = beta = 2`` without inertia needs a velocity clamp to
        stay bounded at all).
    cognitive : float
        Standard PSO attraction to the personal best ``c1``, [0, 4].
    social : float
        Standard PSO attraction to the global best ``c2``, [0, 4].
    space : str
        ``'log'`` (default: the gains are scale factors whose plausible values span decades) or
        ``'linear'``: how a coordinate maps to the normalised domain.
    boundary : str
        What happens to a particle that leaves the box: ``'clip'`` (default) puts it on the
        bound (and zeroes that velocity component in standard PSO); ``'reflect'`` mirrors it
        back into the box (and reverses that velocity component). Clip is the default because
        the ITAE optimum of this problem lies on a bound, which clipped particles can reach.
    """

    algorithm: str = 'apso'
    n_particles: int = 25
    n_iterations: int = 500
    beta: float = 0.5
    alpha0: float = 0.2
    gamma: float = 0.95
    inertia: float = 0.7298
    cognitive: float = 1.49618
    social: float = 1.49618
    space: str = 'log'
    boundary: str = 'clip'

    def __post_init__(self):
        check_choice('algorithm', self.algorithm, ALGORITHMS)
        checked = {
            'n_particles': check_integer('n_particles', self.n_particles, 1, 100000),
            'n_iterations': check_integer('n_iterations', self.n_iterations, 1, 10**7),
            'beta': check_real('beta', self.beta, 0.0, 1.0, min_inclusive=False),
            'alpha0': check_real('alpha0', self.alpha0, 0.0, 1.0, min_inclusive=False),
            'gamma': check_real('gamma', self.gamma, 0.0, 1.0, min_inclusive=False),
            'inertia': check_real('inertia', self.inertia, 0.0, 1.0, max_inclusive=False),
            'cognitive': check_real('cognitive', self.cognitive, 0.0, 4.0),
            'social': check_real('social', self.social, 0.0, 4.0),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)
        check_choice('space', self.space, SPACES)
        check_choice('boundary', self.boundary, BOUNDARY_MODES)
        if self.algorithm == 'pso' and self.cognitive + self.social == 0.0:
            raise TunerError('cognitive=0.0 and social=0.0 are not allowed together: the swarm '
                             'would never move towards a best point; make at least one positive')


def check_bounds(bounds, space):
    """Validate search bounds and return them as ``(lower, upper)`` float64 arrays.

    Parameters
    ----------
    bounds : array_like, shape (dim, 2)
        ``[lower, upper]`` per coordinate, in the coordinate's own unit.
    space : str
        ``'log'`` requires ``0 < lower < upper``; ``'linear'`` requires ``lower < upper``.

    Returns
    -------
    lower, upper : ndarray, shape (dim,)
    """
    try:
        array = np.array(bounds, dtype=np.float64)
    except (TypeError, ValueError):
        raise TunerError(f'bounds={bounds!r} is not allowed: use a (dim, 2) list of '
                         '[lower, upper] numbers') from None
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < 1:
        raise TunerError(f'bounds={bounds!r} is not allowed: use a (dim, 2) list of '
                         '[lower, upper] numbers')
    for index, (lower, upper) in enumerate(array):
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise TunerError(f'bounds[{index}]={[float(lower), float(upper)]} is not allowed: '
                             'use finite numbers with lower < upper')
        if space == 'log' and lower <= 0.0:
            raise TunerError(f'bounds[{index}]={[float(lower), float(upper)]} is not allowed '
                             "with space='log': use 0 < lower < upper (or space='linear')")
    return array[:, 0].copy(), array[:, 1].copy()


def _fold_into_unit_box(unit):
    """Reflect coordinates at 0 and 1 as often as needed; returns (folded, odd reflections)."""
    reflected = np.mod(unit, 2.0)
    folded = np.where(reflected > 1.0, 2.0 - reflected, reflected)
    flipped = np.mod(np.floor(unit), 2.0) == 1.0
    return folded, flipped


class SwarmOptimizer(abc.ABC):
    """Common part of the swarm optimisers: search space, ask/tell, best, history, checkpoints.

    Parameters
    ----------
    bounds : array_like, shape (dim, 2)
        ``[lower, upper]`` per coordinate, in the coordinate's unit (for the tuner: the gains
        KI, KP, KU in the controller's units).
    settings : SwarmSettings
        Optimiser settings; ``settings.algorithm`` must match the class.
    seed : int
        Seed of the numpy ``Generator`` (PCG64); the same seed repeats a run exactly.
    initial_position : array_like, shape (dim,), optional
        A point that replaces particle 0 of the initial swarm (e.g. the default gains), so the
        best found is never worse than it. Must lie inside ``bounds``.

    Notes
    -----
    One iteration is one ``ask()`` (the swarm to evaluate, in the coordinates' own units)
    followed by one ``tell(fitness)``; ``tell`` also moves the swarm, so the state between the
    two calls is complete and a checkpoint taken after ``tell`` resumes exactly.
    The initial swarm is uniform in the normalised box. While no particle has had a finite
    fitness there is no global best to follow: the next swarm is drawn uniformly again.
    """

    algorithm = None

    def __init__(self, bounds, settings=SwarmSettings(), seed=0, initial_position=None):
        if not isinstance(settings, SwarmSettings):
            raise TunerError(f'settings={settings!r} is not allowed: use a SwarmSettings')
        if settings.algorithm != self.algorithm:
            raise TunerError(f'algorithm={settings.algorithm!r} is not allowed for '
                             f'{type(self).__name__}: use {self.algorithm!r} or make_optimizer()')
        self._settings = settings
        self._seed = check_integer('seed', seed, 0)
        self._lower, self._upper = check_bounds(bounds, settings.space)
        self._rng = np.random.default_rng(self._seed)
        shape = (settings.n_particles, self.dim)
        self._unit = self._rng.uniform(size=shape)
        self._positions = self.from_unit(self._unit)
        if initial_position is not None:
            start = np.array(initial_position, dtype=np.float64)
            if (start.shape != (self.dim,) or not np.all(np.isfinite(start))
                    or np.any(start < self._lower) or np.any(start > self._upper)):
                raise TunerError(f'initial_position={initial_position!r} is not allowed: use '
                                 f'{self.dim} finite numbers inside the bounds '
                                 f'{self.bounds.tolist()}')
            self._unit[0] = self.to_unit(start)
            # The caller's point itself is evaluated, not its image through the unit map.
            self._positions[0] = start
        self._iteration = 0
        self._best_position = None
        self._best_unit = None
        self._best_fitness = math.inf
        self._history = []
        self._init_algorithm_state()

    # -- search space ------------------------------------------------------------------------
    @property
    def dim(self):
        """Number of coordinates."""
        return self._lower.size

    @property
    def bounds(self):
        """Search bounds, shape (dim, 2), in the coordinates' units."""
        return np.stack([self._lower, self._upper], axis=1)

    @property
    def settings(self):
        """The :class:`SwarmSettings` of this run."""
        return self._settings

    @property
    def seed(self):
        """Seed of the run."""
        return self._seed

    def to_unit(self, positions):
        """Map positions (coordinates' units) to the normalised box [0, 1]^dim.

        Parameters
        ----------
        positions : array_like, shape (..., dim)

        Returns
        -------
        ndarray, shape (..., dim)
        """
        positions = np.asarray(positions, dtype=np.float64)
        if self._settings.space == 'log':
            return np.log(positions / self._lower) / np.log(self._upper / self._lower)
        return (positions - self._lower) / (self._upper - self._lower)

    def from_unit(self, unit):
        """Map normalised coordinates in [0, 1]^dim to positions (coordinates' units).

        Parameters
        ----------
        unit : array_like, shape (..., dim)

        Returns
        -------
        ndarray, shape (..., dim)
            Clipped onto the bounds, so rounding in the map never leaves the box.
        """
        unit = np.asarray(unit, dtype=np.float64)
        if self._settings.space == 'log':
            positions = self._lower * np.exp(unit * np.log(self._upper / self._lower))
        else:
            positions = self._lower + unit * (self._upper - self._lower)
        return np.clip(positions, self._lower, self._upper)

    def _apply_boundary(self, unit):
        """Bring moved particles back into the box.

        Returns the new unit positions, the mask of coordinates that had left the box and the
        mask of coordinates reflected an odd number of times (always False for clip).
        """
        outside = (unit < 0.0) | (unit > 1.0)
        if self._settings.boundary == 'clip':
            return np.clip(unit, 0.0, 1.0), outside, np.zeros_like(outside)
        folded, flipped = _fold_into_unit_box(unit)
        return folded, outside, flipped

    # -- ask / tell --------------------------------------------------------------------------
    @property
    def iteration(self):
        """Number of completed iterations (``tell`` calls)."""
        return self._iteration

    @property
    def done(self):
        """True once ``settings.n_iterations`` iterations are complete."""
        return self._iteration >= self._settings.n_iterations

    @property
    def best_position(self):
        """Best position found (coordinates' units), or None before any finite fitness."""
        return None if self._best_position is None else self._best_position.copy()

    @property
    def best_fitness(self):
        """Best (smallest) fitness found; ``inf`` before any finite fitness."""
        return self._best_fitness

    @property
    def history(self):
        """One record per completed iteration (list of dict, JSON-ready).

        Keys: ``iteration`` (0-based index), ``best_fitness`` (best so far),
        ``best_position`` (list, coordinates' units, None while no finite fitness),
        ``iteration_best_fitness`` (best of that swarm), ``n_infinite`` (particles with
        ``+inf``), and the ``notes`` given to :meth:`tell`.
        """
        return [dict(record) for record in self._history]

    def ask(self):
        """Return the swarm to evaluate next.

        Returns
        -------
        ndarray, shape (n_particles, dim)
            Positions in the coordinates' units, inside the bounds. Calling ``ask`` again
            before ``tell`` returns the same swarm.
        """
        if self.done:
            raise TunerError(f'ask() after the last iteration: n_iterations='
                             f'{self._settings.n_iterations} are complete')
        return self._positions.copy()

    def fitness_bounds(self):
        """Per particle of :meth:`ask`, a fitness above which it cannot change the state.

        :meth:`tell` replaces the global best only by a smaller fitness and (standard PSO) a
        finite personal best only by a smaller fitness, and moves the swarm with random draws
        that do not depend on the fitness: whether particle i's fitness exceeds ``bounds[i]``
        matters, by how much does not. An evaluator may therefore report any value above the
        bound for a particle whose fitness exceeds it (exact pruning) and the run goes on
        exactly as with the true values; only the history's ``iteration_best_fitness`` and
        ``n_infinite`` see the difference.

        Returns
        -------
        numpy.ndarray, shape (n_particles,)
            Here the global best fitness for every particle (APSO follows only the global
            best); ``+inf`` where every value matters (no finite best yet).
        """
        return np.full(self._settings.n_particles, self._best_fitness)

    def tell(self, fitness, notes=None):
        """Report the fitness of the swarm returned by :meth:`ask` and move the swarm.

        Parameters
        ----------
        fitness : array_like, shape (n_particles,)
            Values to minimise; ``+inf`` marks a failed evaluation. NaN and ``-inf`` are
            refused (an evaluator must map failures to ``+inf``).
        notes : dict, optional
            JSON-ready entries added to this iteration's :attr:`history` record (e.g. the
            control periods the evaluation ran), kept in the checkpoint.
        """
        if self.done:
            raise TunerError(f'tell() after the last iteration: n_iterations='
                             f'{self._settings.n_iterations} are complete')
        fitness = np.array(fitness, dtype=np.float64)
        n_particles = self._settings.n_particles
        if fitness.shape != (n_particles,):
            raise TunerError(f'fitness shape {fitness.shape} is not allowed: use '
                             f'({n_particles},), one value per particle of ask()')
        bad = np.flatnonzero(np.isnan(fitness) | (fitness == -np.inf))
        if bad.size:
            raise TunerError(f'fitness[{bad[0]}]={float(fitness[bad[0]])!r} is not allowed: use '
                             'a number or +inf for a failed evaluation')
        notes = {} if notes is None else notes
        if not isinstance(notes, dict) or set(notes) & {
                'iteration', 'best_fitness', 'best_position', 'iteration_best_fitness',
                'n_infinite'}:
            raise TunerError(f'notes={notes!r:.80} is not allowed: use a dict whose keys are not '
                             'those of the history record (iteration, best_fitness, ...)')
        best_index = int(np.argmin(fitness))
        iteration_best = float(fitness[best_index])
        if iteration_best < self._best_fitness:
            self._best_fitness = iteration_best
            self._best_position = self._positions[best_index].copy()
            self._best_unit = self._unit[best_index].copy()
        self._update_memory(fitness)
        self._history.append({
            'iteration': self._iteration,
            'best_fitness': self._best_fitness,
            'best_position': (None if self._best_position is None
                              else self._best_position.tolist()),
            'iteration_best_fitness': iteration_best,
            'n_infinite': int(np.count_nonzero(np.isinf(fitness))),
            **notes,
        })
        self._iteration += 1
        if not self.done:
            if self._best_unit is None:
                self._unit = self._rng.uniform(size=self._unit.shape)
                self._restart_memory()
            else:
                self._unit = self._move()
            self._positions = self.from_unit(self._unit)

    # -- checkpoints -------------------------------------------------------------------------
    def state_dict(self):
        """Return the complete state as JSON-ready builtins (floats round-trip exactly).

        Returns
        -------
        dict
            Includes the random generator's ``bit_generator.state``, so
            :meth:`from_state` continues the identical random sequence.
        """
        state = {
            'algorithm': self.algorithm,
            'settings': dataclasses.asdict(self._settings),
            'bounds': self.bounds.tolist(),
            'seed': self._seed,
            'iteration': self._iteration,
            'unit_positions': self._unit.tolist(),
            'positions': self._positions.tolist(),
            'best_fitness': self._best_fitness,
            'best_position': None if self._best_position is None else self._best_position.tolist(),
            'best_unit': None if self._best_unit is None else self._best_unit.tolist(),
            'history': self.history,
            'rng': self._rng.bit_generator.state,
        }
        state.update(self._memory_state())
        return state

    @classmethod
    def from_state(cls, state):
        """Rebuild an optimiser from :meth:`state_dict` output (any algorithm).

        Parameters
        ----------
        state : dict

        Returns
        -------
        SwarmOptimizer
            An :class:`AcceleratedPSO` or :class:`StandardPSO` whose next ``ask()`` equals the
            one the saved optimiser would have returned.
        """
        try:
            algorithm = state['algorithm']
            settings = SwarmSettings(**state['settings'])
            optimizer_class = {'apso': AcceleratedPSO, 'pso': StandardPSO}[algorithm]
            optimizer = optimizer_class(state['bounds'], settings, state['seed'])
            optimizer._iteration = check_integer('iteration', state['iteration'], 0,
                                                 settings.n_iterations)
            optimizer._unit = np.array(state['unit_positions'], dtype=np.float64)
            optimizer._positions = np.array(state['positions'], dtype=np.float64)
            optimizer._best_fitness = float(state['best_fitness'])
            if state['best_position'] is not None:
                optimizer._best_position = np.array(state['best_position'], dtype=np.float64)
                optimizer._best_unit = np.array(state['best_unit'], dtype=np.float64)
            optimizer._history = [dict(record) for record in state['history']]
            optimizer._rng.bit_generator.state = state['rng']
            optimizer._restore_memory(state)
        except (KeyError, TypeError, ValueError) as error:
            if isinstance(error, TunerError):
                raise
            raise TunerError(f'optimizer state is not allowed: {type(error).__name__}: {error}; '
                             'use the output of state_dict()') from None
        expected = (settings.n_particles, optimizer.dim)
        if optimizer._unit.shape != expected or optimizer._positions.shape != expected:
            raise TunerError(f'optimizer state positions of shape {optimizer._unit.shape} are '
                             f'not allowed: use {expected}')
        if len(optimizer._history) != optimizer._iteration:
            raise TunerError(f'optimizer state history of {len(optimizer._history)} records is '
                             f'not allowed with iteration={optimizer._iteration}: they must match')
        return optimizer

    # -- algorithm hooks ---------------------------------------------------------------------
    def _init_algorithm_state(self):
        """Create algorithm memory (velocities, personal bests) after the initial swarm."""

    def _update_memory(self, fitness):
        """Update algorithm memory with the fitness of the current swarm."""

    def _restart_memory(self):
        """Reset algorithm memory after a uniform redraw of the swarm."""

    def _memory_state(self):
        """Algorithm memory as JSON-ready builtins."""
        return {}

    def _restore_memory(self, state):
        """Restore algorithm memory from :meth:`_memory_state` output."""

    @abc.abstractmethod
    def _move(self):
        """Return the next normalised swarm (called only when a global best exists)."""


class AcceleratedPSO(SwarmOptimizer):
    """Accelerated PSO (paper eq 33 with eq 35): the paper's tuner.

    ``u <- (1 - beta) u + beta g* + alpha_t eps`` in the normalised box, ``eps ~ N(0, 1)`` per
    particle and dimension, ``alpha_t = alpha0 * gamma**t`` where ``t`` is the index of the
    iteration just evaluated (the first move uses ``alpha0``). ``g*`` is the best point found so
    far (elitist), so the best fitness never increases. Parameters as :class:`SwarmOptimizer`.
    """

    algorithm = 'apso'

    def _move(self):
        settings = self._settings
        alpha = settings.alpha0 * settings.gamma ** (self._iteration - 1)
        noise = self._rng.standard_normal(size=self._unit.shape)
        moved = (1.0 - settings.beta) * self._unit + settings.beta * self._best_unit + alpha * noise
        return self._apply_boundary(moved)[0]


class StandardPSO(SwarmOptimizer):
    """Standard PSO (paper eqs 30-32, Kennedy-Eberhart form with inertia weight).

    ``v <- w v + c1 r1 (p_i - u) + c2 r2 (g* - u)``, ``r1, r2 ~ U(0, 1)`` per particle and
    dimension, ``|v| <= MAX_SPEED``, ``u <- u + v``, all in the normalised box. Velocities start
    at zero, so the first move is pulled by the bests only and no particle starts outside the
    box. A personal best that is still ``+inf`` follows its particle, so it exerts no pull.
    Parameters as :class:`SwarmOptimizer`.
    """

    algorithm = 'pso'

    def __init__(self, bounds, settings=SwarmSettings(algorithm='pso'), seed=0,
                 initial_position=None):
        super().__init__(bounds, settings, seed, initial_position)

    def fitness_bounds(self):
        # The personal best: a particle that does not improve on it changes neither it nor the
        # global best (never above any personal best); +inf while it has none.
        return self._personal_fitness.copy()

    def _init_algorithm_state(self):
        self._velocity = np.zeros_like(self._unit)
        self._personal_unit = self._unit.copy()
        self._personal_fitness = np.full(self._settings.n_particles, math.inf)

    def _update_memory(self, fitness):
        improved = (fitness < self._personal_fitness) | np.isinf(self._personal_fitness)
        self._personal_unit[improved] = self._unit[improved]
        self._personal_fitness[improved] = fitness[improved]

    def _restart_memory(self):
        self._velocity = np.zeros_like(self._unit)
        self._personal_unit = self._unit.copy()

    def _memory_state(self):
        return {'velocity': self._velocity.tolist(),
                'personal_unit': self._personal_unit.tolist(),
                'personal_fitness': self._personal_fitness.tolist()}

    def _restore_memory(self, state):
        self._velocity = np.array(state['velocity'], dtype=np.float64)
        self._personal_unit = np.array(state['personal_unit'], dtype=np.float64)
        self._personal_fitness = np.array(state['personal_fitness'], dtype=np.float64)

    def _move(self):
        settings = self._settings
        r_cognitive = self._rng.uniform(size=self._unit.shape)
        r_social = self._rng.uniform(size=self._unit.shape)
        velocity = (settings.inertia * self._velocity
                    + settings.cognitive * r_cognitive * (self._personal_unit - self._unit)
                    + settings.social * r_social * (self._best_unit - self._unit))
        velocity = np.clip(velocity, -MAX_SPEED, MAX_SPEED)
        moved, outside, flipped = self._apply_boundary(self._unit + velocity)
        if settings.boundary == 'clip':
            velocity[outside] = 0.0
        else:
            velocity[flipped] = -velocity[flipped]
        self._velocity = velocity
        return moved


def make_optimizer(bounds, settings=SwarmSettings(), seed=0, initial_position=None):
    """Create the optimiser named by ``settings.algorithm``.

    Parameters
    ----------
    bounds, settings, seed, initial_position
        As :class:`SwarmOptimizer`.

    Returns
    -------
    SwarmOptimizer
        :class:`AcceleratedPSO` for ``'apso'``, :class:`StandardPSO` for ``'pso'``.
    """
    if not isinstance(settings, SwarmSettings):
        raise TunerError(f'settings={settings!r} is not allowed: use a SwarmSettings')
    optimizer_class = {'apso': AcceleratedPSO, 'pso': StandardPSO}[settings.algorithm]
    return optimizer_class(bounds, settings, seed, initial_position)
