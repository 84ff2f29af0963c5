"""Swarm optimisers on functions with known minima; repeatability, resume, bounds, +inf."""
import json
import math

import numpy as np
import pytest

from ehas_pso_tuner.apso import (AcceleratedPSO, StandardPSO, SwarmOptimizer, SwarmSettings,
                                 _fold_into_unit_box, make_optimizer)
from ehas_pso_tuner.errors import TunerError

SEEDS = range(8)
SHIFTED_MINIMUM = np.array([30.0, 0.5, 2.0])
SHIFTED_BOUNDS = [[1.0, 100.0], [0.01, 10.0], [0.1, 10.0]]


def sphere(x):
    return np.sum(x ** 2, axis=1)


def rosenbrock(x):
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def shifted_quadratic(x):
    """Anisotropic quadratic in log10 coordinates, minimum 0 at SHIFTED_MINIMUM."""
    return np.sum((np.log10(x / SHIFTED_MINIMUM) * np.array([1.0, 2.0, 3.0])) ** 2, axis=1)


def run(optimizer, function):
    while not optimizer.done:
        optimizer.tell(function(optimizer.ask()))
    return optimizer


# Budgets and tolerances: the largest error over 20 seeds measured when these tests were written
# is in the comment; the tolerance leaves a margin of about 3x.
@pytest.mark.parametrize('seed', SEEDS)
def test_apso_paper_settings_sphere(seed):
    # 25 x 200 evaluations, linear box [-5, 5]^3: worst |x| 3.4e-5.
    opt = run(AcceleratedPSO([[-5.0, 5.0]] * 3, SwarmSettings(n_iterations=200, space='linear'),
                             seed), sphere)
    assert np.max(np.abs(opt.best_position)) <= 1e-4


@pytest.mark.parametrize('seed', SEEDS)
def test_apso_paper_settings_shifted_quadratic_in_log_space(seed):
    # 25 x 200 evaluations, log box of 2-3 decades: worst |log10(x / x_min)| 1.4e-5.
    opt = run(AcceleratedPSO(SHIFTED_BOUNDS, SwarmSettings(n_iterations=200), seed),
              shifted_quadratic)
    assert np.max(np.abs(np.log10(opt.best_position / SHIFTED_MINIMUM))) <= 5e-5


@pytest.mark.parametrize('seed', SEEDS)
def test_apso_slow_decay_rosenbrock(seed):
    # The paper's gamma = 0.95 freezes the swarm (alpha_200 = 7e-6) before it has followed the
    # curved valley (median error 0.28 over 20 seeds); gamma = 0.99 with 25 x 1000 evaluations:
    # worst max|x - 1| 3.2e-3.
    settings = SwarmSettings(n_iterations=1000, space='linear', gamma=0.99)
    opt = run(AcceleratedPSO([[-2.0, 2.0]] * 3, settings, seed), rosenbrock)
    assert np.max(np.abs(opt.best_position - 1.0)) <= 1e-2


@pytest.mark.parametrize('seed', SEEDS)
def test_standard_pso_sphere_and_rosenbrock(seed):
    # Sphere 25 x 200: worst 1.0e-8. Rosenbrock 25 x 2000: worst 3.1e-4.
    opt = run(StandardPSO([[-5.0, 5.0]] * 3,
                          SwarmSettings(algorithm='pso', n_iterations=200, space='linear'), seed),
              sphere)
    assert np.max(np.abs(opt.best_position)) <= 3e-8
    opt = run(StandardPSO([[-2.0, 2.0]] * 3,
                          SwarmSettings(algorithm='pso', n_iterations=2000, space='linear'), seed),
              rosenbrock)
    assert np.max(np.abs(opt.best_position - 1.0)) <= 1e-3


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
def test_same_seed_repeats_exactly_and_other_seed_differs(algorithm):
    settings = SwarmSettings(algorithm=algorithm, n_iterations=30)
    first = run(make_optimizer(SHIFTED_BOUNDS, settings, 7), shifted_quadratic)
    second = run(make_optimizer(SHIFTED_BOUNDS, settings, 7), shifted_quadratic)
    other = run(make_optimizer(SHIFTED_BOUNDS, settings, 8), shifted_quadratic)
    assert first.history == second.history
    assert first.state_dict() == second.state_dict()
    assert first.history != other.history


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
@pytest.mark.parametrize('boundary', ['clip', 'reflect'])
def test_resume_from_json_state_equals_uninterrupted_run(algorithm, boundary):
    settings = SwarmSettings(algorithm=algorithm, n_iterations=40, boundary=boundary)
    reference = make_optimizer(SHIFTED_BOUNDS, settings, 3)
    asked = []
    while not reference.done:
        asked.append(reference.ask())
        reference.tell(shifted_quadratic(asked[-1]))

    interrupted = make_optimizer(SHIFTED_BOUNDS, settings, 3)
    for _ in range(17):
        interrupted.tell(shifted_quadratic(interrupted.ask()))
    resumed = SwarmOptimizer.from_state(json.loads(json.dumps(interrupted.state_dict())))
    assert type(resumed) is type(interrupted)
    assert resumed.iteration == 17
    k = 17
    while not resumed.done:
        swarm = resumed.ask()
        np.testing.assert_array_equal(swarm, asked[k])
        resumed.tell(shifted_quadratic(swarm))
        k += 1
    assert resumed.history == reference.history
    assert resumed.state_dict() == reference.state_dict()


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
@pytest.mark.parametrize('space', ['log', 'linear'])
def test_clip_reaches_a_minimum_on_the_bound(algorithm, space):
    # The minimum of a linear function lies on the lower bound: clipping must put particles
    # exactly there and never outside.
    bounds = np.array([[0.5, 50.0], [2.0, 20.0], [1e-3, 1.0]])
    settings = SwarmSettings(algorithm=algorithm, n_iterations=60, space=space)
    opt = make_optimizer(bounds, settings, 0)
    while not opt.done:
        swarm = opt.ask()
        assert np.all(swarm >= bounds[:, 0]) and np.all(swarm <= bounds[:, 1])
        opt.tell(np.sum(swarm / bounds[:, 0], axis=1))
    np.testing.assert_array_equal(opt.best_position, bounds[:, 0])


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
def test_reflect_keeps_particles_inside_and_off_the_bound(algorithm):
    bounds = np.array([[0.5, 50.0], [2.0, 20.0], [1e-3, 1.0]])
    settings = SwarmSettings(algorithm=algorithm, n_iterations=60, boundary='reflect')
    opt = make_optimizer(bounds, settings, 0)
    on_bound = 0
    while not opt.done:
        swarm = opt.ask()
        assert np.all(swarm >= bounds[:, 0]) and np.all(swarm <= bounds[:, 1])
        on_bound += np.count_nonzero(swarm == bounds[:, 0])
        opt.tell(np.sum(swarm / bounds[:, 0], axis=1))
    # Reflection mirrors rather than stops, so landing exactly on a bound has probability zero.
    assert on_bound == 0
    # It approaches the bound but stays off it (the reason 'clip' is the default when the
    # optimum sits on a bound): within 5 % here, strictly inside.
    assert np.all(opt.best_position > bounds[:, 0])
    np.testing.assert_allclose(opt.best_position, bounds[:, 0], rtol=5e-2)


def test_fold_into_unit_box():
    unit = np.array([0.25, 1.3, -0.2, 2.5, -1.25, 1.0, 0.0, 3.1])
    folded, flipped = _fold_into_unit_box(unit)
    np.testing.assert_allclose(folded, [0.25, 0.7, 0.2, 0.5, 0.75, 1.0, 0.0, 0.9], atol=1e-15)
    assert flipped.tolist() == [False, True, True, False, False, True, False, True]


def test_log_space_maps_geometrically():
    opt = AcceleratedPSO([[1e-2, 1e2]] * 3, SwarmSettings(n_particles=4000, n_iterations=1), 0)
    swarm = opt.ask()
    # Log-uniform over four decades: a quarter of the particles in each decade.
    decade_counts = np.histogram(np.log10(swarm[:, 0]), bins=[-2, -1, 0, 1, 2])[0]
    np.testing.assert_allclose(decade_counts / 4000, 0.25, atol=0.03)
    np.testing.assert_allclose(opt.from_unit(opt.to_unit(swarm)), swarm, rtol=1e-14)
    np.testing.assert_allclose(opt.from_unit([0.5, 0.5, 0.5]), [1.0, 1.0, 1.0], rtol=1e-15)


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
def test_infinite_fitness_never_becomes_best(algorithm):
    # Failed episodes where KI > 10 (+inf); the finite part has its minimum on that edge.
    def fitness(x):
        return np.where(x[:, 0] > 10.0, np.inf, shifted_quadratic(x))

    opt = make_optimizer(SHIFTED_BOUNDS, SwarmSettings(algorithm=algorithm, n_iterations=80), 1)
    run(opt, fitness)
    assert math.isfinite(opt.best_fitness)
    assert opt.best_position[0] <= 10.0
    assert all(math.isfinite(record['best_fitness']) for record in opt.history)
    assert sum(record['n_infinite'] for record in opt.history) > 0


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
def test_all_infinite_iterations_keep_searching(algorithm):
    calls = []

    def fitness(x):
        calls.append(x)
        return np.full(len(x), np.inf) if len(calls) <= 3 else shifted_quadratic(x)

    opt = make_optimizer(SHIFTED_BOUNDS, SwarmSettings(algorithm=algorithm, n_iterations=150), 2)
    opt.tell(fitness(opt.ask()))
    assert opt.best_fitness == math.inf and opt.best_position is None
    assert opt.history[0]['best_position'] is None and opt.history[0]['n_infinite'] == 25
    run(opt, fitness)
    # Without a best the swarm is redrawn, not frozen: the swarms differ.
    assert not np.array_equal(calls[0], calls[1]) and not np.array_equal(calls[1], calls[2])
    assert np.max(np.abs(np.log10(opt.best_position / SHIFTED_MINIMUM))) <= 1e-2


@pytest.mark.parametrize('algorithm', ['apso', 'pso'])
def test_initial_position_is_particle_zero_and_never_beaten_by_worse(algorithm):
    start = np.array([3.3, 0.77, 1.1])
    opt = make_optimizer(SHIFTED_BOUNDS, SwarmSettings(algorithm=algorithm, n_iterations=5), 4,
                         initial_position=start)
    swarm = opt.ask()
    np.testing.assert_array_equal(swarm[0], start)
    # Everything else is far worse than the start: the start must stay the best.
    opt.tell(np.where(np.arange(25) == 0, 1.0, 100.0))
    np.testing.assert_array_equal(opt.best_position, start)
    while not opt.done:
        opt.tell(np.full(25, 100.0))
    assert opt.best_fitness == 1.0
    np.testing.assert_array_equal(opt.best_position, start)


def test_apso_moves_follow_eq_33_in_the_unit_box():
    # One move from a known state, recomputed by hand with the same random stream.
    settings = SwarmSettings(n_particles=5, n_iterations=3, space='linear')
    opt = AcceleratedPSO([[0.0, 10.0]] * 3, settings, 11)
    unit = opt.to_unit(opt.ask())
    fitness = np.arange(5.0)[::-1]
    rng = np.random.default_rng()
    rng.bit_generator.state = opt.state_dict()['rng']
    opt.tell(fitness)
    expected = np.clip(0.5 * unit + 0.5 * unit[4] + 0.2 * rng.standard_normal((5, 3)), 0.0, 1.0)
    np.testing.assert_allclose(opt.to_unit(opt.ask()), expected, atol=1e-15)
    # Second move: alpha_1 = alpha0 * gamma.
    unit = opt.to_unit(opt.ask())
    opt.tell(np.full(5, 10.0))
    expected = np.clip(0.5 * unit + 0.5 * opt.to_unit(opt.best_position)
                       + 0.2 * 0.95 * rng.standard_normal((5, 3)), 0.0, 1.0)
    np.testing.assert_allclose(opt.to_unit(opt.ask()), expected, atol=1e-14)


@pytest.mark.parametrize('field, value', [
    ('algorithm', 'ga'), ('n_particles', 0), ('n_particles', 2.5), ('n_particles', True),
    ('n_iterations', 0), ('beta', 0.0), ('beta', 1.5), ('alpha0', -0.1), ('alpha0', math.nan),
    ('gamma', 0.0), ('gamma', 1.01), ('inertia', 1.0), ('cognitive', -1.0), ('social', 5.0),
    ('space', 'LOG'), ('boundary', 'wrap'),
])
def test_bad_settings_name_the_setting(field, value):
    with pytest.raises(TunerError, match=f'^{field}='):
        SwarmSettings(**{field: value})


def test_bad_inputs_are_refused():
    with pytest.raises(TunerError, match=r"bounds\[1\].*space='log'"):
        AcceleratedPSO([[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(TunerError, match=r'bounds\[0\]'):
        AcceleratedPSO([[2.0, 1.0]], SwarmSettings(space='linear'))
    with pytest.raises(TunerError, match='bounds='):
        AcceleratedPSO([1.0, 2.0])
    with pytest.raises(TunerError, match='initial_position='):
        AcceleratedPSO([[1.0, 2.0]], initial_position=[3.0])
    with pytest.raises(TunerError, match="algorithm='pso' is not allowed for AcceleratedPSO"):
        AcceleratedPSO([[1.0, 2.0]], SwarmSettings(algorithm='pso'))
    with pytest.raises(TunerError, match='seed='):
        AcceleratedPSO([[1.0, 2.0]], seed=-1)
    opt = AcceleratedPSO([[1.0, 2.0]], SwarmSettings(n_particles=3, n_iterations=1))
    with pytest.raises(TunerError, match=r'fitness shape \(2,\)'):
        opt.tell([1.0, 2.0])
    with pytest.raises(TunerError, match=r'fitness\[1\]=nan'):
        opt.tell([1.0, math.nan, 2.0])
    with pytest.raises(TunerError, match=r'fitness\[2\]=-inf'):
        opt.tell([1.0, 1.0, -math.inf])
    opt.tell([1.0, 2.0, 3.0])
    assert opt.done
    with pytest.raises(TunerError, match='ask\\(\\) after the last iteration'):
        opt.ask()
    with pytest.raises(TunerError, match='optimizer state'):
        SwarmOptimizer.from_state({'algorithm': 'apso'})
