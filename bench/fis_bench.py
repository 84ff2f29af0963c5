"""Benchmark figures of the fuzzy inference: ``scripts/bench.sh flc_eval_ns``."""
import time

import numpy as np

from ehas_fuzzy_controller.fis import LITERAL_RULES, evaluate_batch, evaluate_reference, validate_rules

FAST_BATCH = 1_000_000
REFERENCE_BATCH = 20_000
REPEATS = 5


def _best_time(function, repeats):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def flc_eval_figures():
    """Fast batch and reference inference cost, amortised per evaluation.

    Returns
    -------
    list of tuple
        ``[('flc_eval_ns', ns, 'ns'), ('flc_reference_eval_ns', ns, 'ns')]``: best of
        ``REPEATS`` runs over uniform random inputs on [-1, 1]^2 with the literal table.
    """
    rules = validate_rules(LITERAL_RULES)
    rng = np.random.default_rng(0)
    error_input = rng.uniform(-1.0, 1.0, FAST_BATCH)
    error_rate_input = rng.uniform(-1.0, 1.0, FAST_BATCH)
    out = np.empty(FAST_BATCH)
    evaluate_batch(error_input[:8], error_rate_input[:8], rules, out[:8])
    fast = _best_time(lambda: evaluate_batch(error_input, error_rate_input, rules, out), REPEATS)
    reference = _best_time(lambda: evaluate_reference(error_input[:REFERENCE_BATCH],
                                                      error_rate_input[:REFERENCE_BATCH], rules),
                           REPEATS)
    return [('flc_eval_ns', fast / FAST_BATCH * 1e9, 'ns'),
            ('flc_reference_eval_ns', reference / REFERENCE_BATCH * 1e9, 'ns')]
