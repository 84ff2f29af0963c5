"""What a study run covers: the full run of docs/paper.md or the quick one of the test suite."""
import dataclasses

import numpy as np


def _sweep_openings():
    # 8e-5 .. 300e-5 m, denser around the paper's 229e-5 / 235e-5 m.
    coarse = [8e-5, 25e-5, 50e-5, 75e-5, 100e-5, 125e-5, 150e-5, 175e-5, 190e-5]
    dense = [200e-5, 210e-5, 215e-5, 220e-5, 225e-5, 229e-5, 232e-5, 235e-5, 240e-5, 245e-5,
             250e-5]
    tail = [260e-5, 275e-5, 300e-5]
    return tuple(coarse + dense + tail)


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Sizes of one study run (SI units; budgets in particles x iterations).

    Attributes
    ----------
    name : str
        ``'full'`` or ``'quick'``.
    leakage_openings : tuple of float
        X0 sweep (m).
    search_error_gains, search_error_rate_gains, search_output_gains : tuple of float
        Grid of the paper-like hand-tuned FLC search (1/m, s/m, V).
    search_openings : tuple of float
        X0 values of that search (m).
    dead_volumes : tuple of float
        Dead volumes per chamber of the solver study (m^3).
    solver_openings : tuple of float
        X0 values of the solver study (m).
    duration : float or None
        Episode length (s); None: the scenario's 20 s.
    tuning_particles, tuning_iterations : int
        Budget of the PSO-FLC run (the demo's default budget).
    robust_iterations : int
        Iterations of the robust tuning runs (same particles).
    robust_openings : tuple of float
        X0 values the robust fitness runs every particle at (m).
    comparison_particles, comparison_iterations, comparison_seeds : int
        Budget of each optimiser run of the comparison and the number of seeds.
    """

    name: str
    leakage_openings: tuple
    search_error_gains: tuple
    search_error_rate_gains: tuple
    search_output_gains: tuple
    search_openings: tuple
    dead_volumes: tuple
    solver_openings: tuple
    duration: float
    tuning_particles: int
    tuning_iterations: int
    robust_iterations: int
    robust_openings: tuple
    comparison_particles: int
    comparison_iterations: int
    comparison_seeds: int

    def as_dict(self):
        """Plain dict (lists for tuples) for the results file."""
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}


def full_config(paper_budget=False):
    """The run behind docs/paper.md.

    Parameters
    ----------
    paper_budget : bool
        Optimiser comparison at the paper's 25 x 500 with 10 seeds (about 35 min of episodes on
        two idle cores) instead of the default 25 x 100 with 5 seeds.
    """
    return StudyConfig(
        name='full-paper-budget' if paper_budget else 'full',
        leakage_openings=_sweep_openings(),
        search_error_gains=tuple(np.geomspace(1e3, 3e4, 8)),
        search_error_rate_gains=tuple(np.geomspace(0.1, 100.0, 7)),
        search_output_gains=tuple(np.geomspace(0.25, 4.0, 5)),
        search_openings=(8e-5, 50e-5, 100e-5, 150e-5, 200e-5, 215e-5, 229e-5, 245e-5, 275e-5,
                         300e-5),
        dead_volumes=(0.25e-4, 0.5e-4, 0.75e-4, 1e-4, 1.5e-4, 2e-4),
        solver_openings=tuple(np.round(np.arange(8e-5, 301e-5, 8e-5), 7)) + (
            220e-5, 225e-5, 229e-5, 235e-5, 250e-5, 260e-5, 275e-5, 290e-5),
        duration=None,
        tuning_particles=25,
        tuning_iterations=100,
        # Each robust particle runs 4 episodes: 60 iterations (alpha down to 5 % of alpha0)
        # keep the two runs at about the cost of the PSO-FLC run each.
        robust_iterations=60,
        robust_openings=(8e-5, 150e-5, 235e-5, 300e-5),
        comparison_particles=25,
        comparison_iterations=500 if paper_budget else 100,
        comparison_seeds=10 if paper_budget else 5,
    )


def quick_config():
    """A few-second run for the test suite: the same code paths on small grids, 5 s episodes."""
    return StudyConfig(
        name='quick',
        leakage_openings=(8e-5, 100e-5, 235e-5, 300e-5),
        search_error_gains=(2e3, 1e4),
        search_error_rate_gains=(1.0, 10.0),
        search_output_gains=(0.5, 1.0),
        search_openings=(8e-5, 235e-5),
        dead_volumes=(0.5e-4, 1e-4),
        solver_openings=(8e-5, 235e-5, 300e-5),
        duration=5.0,
        tuning_particles=6,
        tuning_iterations=4,
        robust_iterations=3,
        robust_openings=(8e-5, 235e-5),
        comparison_particles=6,
        comparison_iterations=4,
        comparison_seeds=2,
    )
