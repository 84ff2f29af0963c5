"""Mamdani fuzzy inference system of the paper (section 3.3, Table 1) with MATLAB's default semantics.

Two inputs (E, dE) and one output (dU), all on the normalised universe [-1, 1], seven triangular
terms ``NB NM NS Z PS PM PB`` per variable with centres -1, -2/3, ..., 1 and half-width 1/3. The
outer terms are full triangles centred on the universe edge (MATLAB's ``[-1.333 -1 -0.6667]``
layout): inputs are clipped to [-1, 1], so on the input side NB and PB act as shoulders, while on
the output side only their inner half lies inside the universe, so the largest output magnitude is
the centroid of that half-triangle (about 0.89), not 1.

Inference is MATLAB's Mamdani default: AND = min, implication = min, aggregation = max, centroid
over the 101 points ``linspace(-1, 1, 101)``. If no rule fires the output is 0, the midpoint of the
output range, as MATLAB's ``evalfis`` does; with a complete 7x7 table and these overlapping terms
at least one rule always fires, so this only happens with tables that have gaps (``NO_RULE``).

``evaluate_reference`` is the 49-rule brute force on the 101-point grid; ``evaluate`` is the fast
kernel used by the controller: at most four rules fire, and the clipped-triangle sums on the grid
are read from prefix tables instead of being summed point by point (see docs/controller.md).
The kernels use numba's numpy error model: their divisors are non-zero constants, and a raise
check per division would only cost time in the control loop.
"""
import hashlib
import math

import numpy as np
from numba import njit

from .errors import FuzzyControllerError

TERMS = ('NB', 'NM', 'NS', 'Z', 'PS', 'PM', 'PB')
N_TERMS = len(TERMS)
NO_RULE = -1
"""Rule-table entry for a cell without a rule (a table with gaps)."""

# Shared breakpoints, so that neighbouring triangles meet at bit-identical abscissae and the
# fast kernel's choice of the two active terms can never disagree with the reference.
BREAKPOINTS = np.array([-4.0 / 3.0, -1.0, -2.0 / 3.0, -1.0 / 3.0, 0.0,
                        1.0 / 3.0, 2.0 / 3.0, 1.0, 4.0 / 3.0])
MF_PARAMETERS = np.stack([BREAKPOINTS[k:k + 3] for k in range(N_TERMS)])
"""(7, 3) trimf parameters ``[a b c]`` of each term, identical for E, dE and dU."""
TERM_CENTRES = BREAKPOINTS[1:1 + N_TERMS].copy()
MF_HALF_WIDTH = 1.0 / 3.0
N_OUTPUT_POINTS = 101
OUTPUT_POINTS = np.linspace(-1.0, 1.0, N_OUTPUT_POINTS)
_POINTS_PER_UNIT = (N_OUTPUT_POINTS - 1) / 2.0


def _rule_table(rows):
    return np.array([[TERMS.index(name) for name in row.split()] for row in rows], dtype=np.int64)


# Table 1 reordered to [error_term, error_rate_term] with both axes NB..PB (the paper prints the
# rows PB..NB and the columns PB..NB).
LITERAL_RULES = _rule_table((
    'NB NB NB NM NS NS Z',    # E = NB
    'NB NB NM NS NS Z  PS',   # E = NM
    'NB NM NS NS Z  PS PS',   # E = NS
    'NM NS NS Z  PS PS PM',   # E = Z
    'NS NS Z  PS PS PM PM',   # E = PS
    'NS Z  PS PS PM PM PB',   # E = PM
    'Z  PS PS PM PM PB PB',   # E = PB
))
LITERAL_RULES.setflags(write=False)

# Table 1 depends only on the anti-diagonal index E + dE except for the three cells on
# E + dE = -4 (NB,NS), (NM,NM), (NS,NB), printed NB where the mirror cells of the positive half
# say PM; the odd-symmetric table mirrors the positive half there (NB -> NM).
ODD_SYMMETRIC_RULES = _rule_table((
    'NB NB NM NM NS NS Z',
    'NB NM NM NS NS Z  PS',
    'NM NM NS NS Z  PS PS',
    'NM NS NS Z  PS PS PM',
    'NS NS Z  PS PS PM PM',
    'NS Z  PS PS PM PM PB',
    'Z  PS PS PM PM PB PB',
))
ODD_SYMMETRIC_RULES.setflags(write=False)

#: Rule tables by name: the controller node's ``rule_table`` parameter, the tuner's settings and
#: ``draw_surface --rules`` all select from this one mapping.
RULE_TABLES = {'literal': LITERAL_RULES, 'odd_symmetric': ODD_SYMMETRIC_RULES}


def builtin_table_name(rules):
    """Name of the built-in table (:data:`RULE_TABLES`) equal to ``rules``, or None."""
    for name, table in RULE_TABLES.items():
        if np.array_equal(table, rules):
            return name
    return None


def rules_sha256(rules):
    """SHA-256 (64 hex digits) of a rule table's 49 entries as little-endian int64, row-major.

    What identifies a table wherever it travels (the controller's ``rules`` service, tuning
    checkpoints, the phrase of :func:`describe_rules`): two tables are the same table exactly
    when their hashes are equal, whatever file or name they came from.

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        Rule table (``validate_rules`` is applied).

    Returns
    -------
    str
    """
    return hashlib.sha256(validate_rules(rules).astype('<i8').tobytes()).hexdigest()


def describe_rules(rules):
    """One phrase that identifies a rule table in logs, diagnostics and recordings.

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        Rule table (``validate_rules`` is applied).

    Returns
    -------
    str
        Rule count, the built-in table it equals (or ``not a built-in table``) and the first 12
        hex digits of the SHA-256 of its 49 entries as int64 (row-major), so two recordings can
        be told apart by the table they ran even when the file names agree, e.g.
        ``49 rules, the literal table, sha256 1c2d...``.
    """
    table = validate_rules(rules)
    name = builtin_table_name(table)
    digest = rules_sha256(table)[:12]
    return (f'{int(np.sum(table != NO_RULE))} rules, '
            f'{"not a built-in table" if name is None else f"the {name} table"}, sha256 {digest}')


def validate_rules(rules):
    """Check a rule table and return it as a C-contiguous int64 ``(7, 7)`` array.

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        ``rules[error_term, error_rate_term]`` = output term index 0..6 (``TERMS`` order) or
        ``NO_RULE`` (-1) for a cell without a rule.

    Returns
    -------
    numpy.ndarray
        A read-only int64 copy of the table, safe to pass to the numba kernels.

    Raises
    ------
    FuzzyControllerError
        If the shape, dtype or an entry is not allowed.
    """
    table = np.asarray(rules)
    if table.shape != (N_TERMS, N_TERMS):
        raise FuzzyControllerError(
            f'rules: shape {table.shape} is not allowed; expected ({N_TERMS}, {N_TERMS}) '
            f'indexed [error_term, error_rate_term]')
    if table.dtype == np.bool_ or not np.issubdtype(table.dtype, np.integer):
        raise FuzzyControllerError(
            f'rules: dtype {table.dtype} is not allowed; expected integer term indices')
    bad = np.argwhere((table < NO_RULE) | (table >= N_TERMS))
    if bad.size:
        i, j = bad[0]
        raise FuzzyControllerError(
            f'rules[{i}, {j}] (E={TERMS[i]}, dE={TERMS[j]}): value {table[i, j]} is not allowed; '
            f'expected an output term index 0..{N_TERMS - 1} or NO_RULE ({NO_RULE})')
    # Always a read-only copy: numba compiles a kernel once per argument type, and a writeable
    # table (from a file) and a read-only one (the built-in tables) are two types; the episode
    # kernels take tens of seconds to compile.
    table = np.array(table, dtype=np.int64, order='C')
    table.setflags(write=False)
    return table


@njit(cache=True, error_model='numpy')
def triangular_membership(x, a, b, c):
    """MATLAB ``trimf``: membership grade of ``x`` in the triangle ``[a b c]``.

    Parameters
    ----------
    x : float
        Point of the normalised universe (dimensionless).
    a, b, c : float
        Left foot, peak and right foot, ``a <= b <= c``.

    Returns
    -------
    float
        Grade in [0, 1]; 0 for NaN, like MATLAB's comparisons.
    """
    # Same branch structure as trimf.m so grades match MATLAB's to the last bit.
    if a < x < b:
        return (x - a) / (b - a)
    if b < x < c:
        return (c - x) / (c - b)
    if x == b:
        return 1.0
    return 0.0


@njit(cache=True, error_model='numpy')
def _fill_memberships(x, out):
    for n in range(x.shape[0]):
        for k in range(N_TERMS):
            out[n, k] = triangular_membership(
                x[n], MF_PARAMETERS[k, 0], MF_PARAMETERS[k, 1], MF_PARAMETERS[k, 2])


def membership_grades(x):
    """Grades of every term at each point.

    Parameters
    ----------
    x : array_like of float
        Points of the normalised universe (dimensionless); not clipped here.

    Returns
    -------
    numpy.ndarray
        Shape ``x.shape + (7,)``, term order ``TERMS``.
    """
    points = np.ascontiguousarray(np.asarray(x, dtype=np.float64).ravel())
    out = np.empty((points.size, N_TERMS))
    _fill_memberships(points, out)
    return out.reshape(np.shape(x) + (N_TERMS,))


OUTPUT_MEMBERSHIP = np.ascontiguousarray(membership_grades(OUTPUT_POINTS).T)
"""(7, 101) grade of each output term at each output point."""


def aggregated_output(error_input, error_rate_input, rules=LITERAL_RULES,
                      points=OUTPUT_POINTS):
    """Aggregated output membership (min implication, max aggregation) of all 49 rules.

    For comparing defuzzifiers of other engines on their own output points; the controller
    uses :func:`evaluate_reference` / :func:`evaluate`.

    Parameters
    ----------
    error_input, error_rate_input : array_like of float, shape (n,)
        Scaled inputs E and dE (dimensionless); clipped to [-1, 1].
    rules : array_like of int, shape (7, 7)
        Rule table (see ``validate_rules``).
    points : array_like of float, shape (m,)
        Output points (dimensionless).

    Returns
    -------
    numpy.ndarray, shape (n, m)
        Grade of the aggregated output set at each point.
    """
    table = validate_rules(rules)
    grade_e = membership_grades(np.clip(np.asarray(error_input, dtype=np.float64), -1.0, 1.0))
    grade_de = membership_grades(np.clip(np.asarray(error_rate_input, dtype=np.float64),
                                         -1.0, 1.0))
    output_membership = membership_grades(np.asarray(points, dtype=np.float64)).T
    aggregated = np.zeros((grade_e.shape[0], output_membership.shape[1]))
    for i in range(N_TERMS):
        for j in range(N_TERMS):
            term = table[i, j]
            if term == NO_RULE:
                continue
            strength = np.minimum(grade_e[:, i], grade_de[:, j])
            np.maximum(aggregated, np.minimum(strength[:, None], output_membership[term]),
                       out=aggregated)
    return aggregated


def evaluate_reference(error_input, error_rate_input, rules=LITERAL_RULES):
    """Brute-force Mamdani inference over all 49 rules on the 101-point output grid.

    Parameters
    ----------
    error_input, error_rate_input : array_like of float
        Scaled inputs E and dE (dimensionless), broadcast together; clipped to [-1, 1].
    rules : array_like of int, shape (7, 7)
        Rule table (see ``validate_rules``).

    Returns
    -------
    numpy.ndarray or float
        dU in [-1, 1] (dimensionless), shape of the broadcast inputs; 0 where no rule fires,
        NaN where an input is NaN.
    """
    table = validate_rules(rules)
    e_in, de_in = np.broadcast_arrays(np.asarray(error_input, dtype=np.float64),
                                      np.asarray(error_rate_input, dtype=np.float64))
    shape = e_in.shape
    e_flat = e_in.ravel()
    de_flat = de_in.ravel()
    result = np.empty(e_flat.size)
    chunk = 2048
    for start in range(0, e_flat.size, chunk):
        stop = min(start + chunk, e_flat.size)
        aggregated = aggregated_output(e_flat[start:stop], de_flat[start:stop], table)
        area = aggregated.sum(axis=1)
        moment = aggregated @ OUTPUT_POINTS
        fired = area > 0.0
        result[start:stop] = np.where(fired, moment / np.where(fired, area, 1.0), 0.0)
    result[np.isnan(e_flat) | np.isnan(de_flat)] = np.nan
    if shape == ():
        return float(result[0])
    return result.reshape(shape)


def _shape_tables():
    """Prefix tables of the 13 grid shapes the fast kernel clips.

    Shapes 0..6 are the output terms; shape 7 + k is min(term k, term k + 1), the overlap of two
    neighbours (apex 0.5), which the kernel subtracts because the aggregate of two overlapping
    clipped triangles is their sum minus their pointwise minimum.
    """
    values = [OUTPUT_MEMBERSHIP[k] for k in range(N_TERMS)]
    apex = [1.0] * N_TERMS
    centre = list(TERM_CENTRES)
    for k in range(N_TERMS - 1):
        values.append(np.minimum(OUTPUT_MEMBERSHIP[k], OUTPUT_MEMBERSHIP[k + 1]))
        apex.append(0.5)
        centre.append(0.5 * (TERM_CENTRES[k] + TERM_CENTRES[k + 1]))
    values = np.array(values)
    moments = values * OUTPUT_POINTS
    n_shapes = values.shape[0]
    # left[j, p] = sum over q < p, right[j, p] = sum over q >= p: both tails are summed from
    # their own outer end, so a clipped tail keeps full relative accuracy even when the clip
    # level is tiny (no difference of two large partial sums).
    left_area = np.zeros((n_shapes, N_OUTPUT_POINTS + 1))
    left_moment = np.zeros((n_shapes, N_OUTPUT_POINTS + 1))
    right_area = np.zeros((n_shapes, N_OUTPUT_POINTS + 1))
    right_moment = np.zeros((n_shapes, N_OUTPUT_POINTS + 1))
    left_area[:, 1:] = np.cumsum(values, axis=1)
    left_moment[:, 1:] = np.cumsum(moments, axis=1)
    right_area[:, :-1] = np.cumsum(values[:, ::-1], axis=1)[:, ::-1]
    right_moment[:, :-1] = np.cumsum(moments[:, ::-1], axis=1)[:, ::-1]
    first = np.array([np.flatnonzero(v > 0.0)[0] for v in values], dtype=np.int64)
    last = np.array([np.flatnonzero(v > 0.0)[-1] for v in values], dtype=np.int64)
    return (np.array(apex), np.array(centre), first, last,
            left_area, left_moment, right_area, right_moment)


(_SHAPE_APEX, _SHAPE_CENTRE, _SHAPE_FIRST, _SHAPE_LAST,
 _LEFT_AREA, _LEFT_MOMENT, _RIGHT_AREA, _RIGHT_MOMENT) = _shape_tables()
_OVERLAP_SHAPE = N_TERMS


@njit(cache=True, inline='always', error_model='numpy')
def _clipped_sums(shape, level):
    """Sum and first moment over the output grid of min(level, shape), 0 < level."""
    apex = _SHAPE_APEX[shape]
    if level >= apex:
        return _RIGHT_AREA[shape, 0], _RIGHT_MOMENT[shape, 0]
    # Grid points strictly above the clip level lie within +-reach of the centre (slope 3);
    # an index off by one from rounding only moves a point whose grade equals the level.
    reach = (apex - level) * MF_HALF_WIDTH
    centre = _SHAPE_CENTRE[shape]
    first = max(math.ceil((centre - reach + 1.0) * _POINTS_PER_UNIT), _SHAPE_FIRST[shape])
    last = min(math.floor((centre + reach + 1.0) * _POINTS_PER_UNIT), _SHAPE_LAST[shape])
    if last < first:
        return _RIGHT_AREA[shape, 0], _RIGHT_MOMENT[shape, 0]
    count = last - first + 1
    area = _LEFT_AREA[shape, first] + _RIGHT_AREA[shape, last + 1] + level * count
    moment = (_LEFT_MOMENT[shape, first] + _RIGHT_MOMENT[shape, last + 1]
              + level * count * 0.5 * (OUTPUT_POINTS[first] + OUTPUT_POINTS[last]))
    return area, moment


@njit(cache=True, inline='always', error_model='numpy')
def _fuzzify(x):
    """Lower active term index and the grades of it and the next term, x in [-1, 1]."""
    lower = min(int((x + 1.0) * 3.0), N_TERMS - 2)
    if x < BREAKPOINTS[lower + 1]:
        lower -= 1
    elif x > BREAKPOINTS[lower + 2]:
        lower += 1
    grade_lower = triangular_membership(
        x, BREAKPOINTS[lower], BREAKPOINTS[lower + 1], BREAKPOINTS[lower + 2])
    grade_upper = triangular_membership(
        x, BREAKPOINTS[lower + 1], BREAKPOINTS[lower + 2], BREAKPOINTS[lower + 3])
    return lower, grade_lower, grade_upper


@njit(cache=True, inline='always', error_model='numpy')
def _fired_term(term, strength):
    return term if (term != NO_RULE and strength > 0.0) else NO_RULE


@njit(cache=True, error_model='numpy')
def evaluate(error_input, error_rate_input, rules):
    """Fast Mamdani inference (numba): equals ``evaluate_reference`` to <= 1e-12.

    Parameters
    ----------
    error_input, error_rate_input : float
        Scaled inputs E and dE (dimensionless); clipped to [-1, 1].
    rules : numpy.ndarray of int64, shape (7, 7)
        Rule table already checked by ``validate_rules`` (not re-checked here: this runs in the
        control loop).

    Returns
    -------
    float
        dU (dimensionless); 0 if no rule fires, NaN if an input is NaN.
    """
    if error_input != error_input or error_rate_input != error_rate_input:
        return np.nan
    e = min(max(error_input, -1.0), 1.0)
    de = min(max(error_rate_input, -1.0), 1.0)
    i, grade_e0, grade_e1 = _fuzzify(e)
    j, grade_de0, grade_de1 = _fuzzify(de)
    # The 2x2 block of cells around (E, dE) holds every rule with a non-zero firing strength.
    w00 = min(grade_e0, grade_de0)
    w01 = min(grade_e0, grade_de1)
    w10 = min(grade_e1, grade_de0)
    w11 = min(grade_e1, grade_de1)
    k00 = _fired_term(rules[i, j], w00)
    k01 = _fired_term(rules[i, j + 1], w01)
    k10 = _fired_term(rules[i + 1, j], w10)
    k11 = _fired_term(rules[i + 1, j + 1], w11)
    lowest = N_TERMS
    highest = NO_RULE
    for k in (k00, k01, k10, k11):
        if k != NO_RULE:
            lowest = min(lowest, k)
            highest = max(highest, k)
    area = 0.0
    moment = 0.0
    previous_strength = 0.0
    for k in range(lowest, highest + 1):
        # Aggregation by max: one clip level per output term.
        strength = 0.0
        if k00 == k:
            strength = max(strength, w00)
        if k01 == k:
            strength = max(strength, w01)
        if k10 == k:
            strength = max(strength, w10)
        if k11 == k:
            strength = max(strength, w11)
        if strength > 0.0:
            term_area, term_moment = _clipped_sums(k, strength)
            area += term_area
            moment += term_moment
            if previous_strength > 0.0:
                # max(a, b) = a + b - min(a, b) on the overlap of terms k - 1 and k.
                overlap_area, overlap_moment = _clipped_sums(
                    _OVERLAP_SHAPE + k - 1, min(previous_strength, strength))
                area -= overlap_area
                moment -= overlap_moment
        previous_strength = strength
    if area <= 0.0:
        return 0.0
    return moment / area


@njit(cache=True, error_model='numpy')
def evaluate_batch(error_input, error_rate_input, rules, out):
    """``evaluate`` over 1-D arrays (numba), writing into ``out``.

    Parameters
    ----------
    error_input, error_rate_input : numpy.ndarray of float64, shape (N,)
        Scaled inputs E and dE (dimensionless).
    rules : numpy.ndarray of int64, shape (7, 7)
        Rule table checked by ``validate_rules``.
    out : numpy.ndarray of float64, shape (N,)
        Receives dU (dimensionless).
    """
    for n in range(error_input.shape[0]):
        out[n] = evaluate(error_input[n], error_rate_input[n], rules)


def control_surface(rules=LITERAL_RULES, points_per_axis=101):
    """dU on a regular grid of the normalised input plane, by the fast kernel.

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        Rule table.
    points_per_axis : int
        Grid points per axis on [-1, 1], >= 2.

    Returns
    -------
    tuple of numpy.ndarray
        ``(error_input, error_rate_input, output)``, each ``(n, n)`` with the error along axis 0
        and the error rate along axis 1 (dimensionless).
    """
    if isinstance(points_per_axis, bool) or not isinstance(points_per_axis, (int, np.integer)) \
            or points_per_axis < 2:
        raise FuzzyControllerError(
            f'control_surface points_per_axis: value {points_per_axis!r} is not allowed; '
            f'expected an integer >= 2')
    table = validate_rules(rules)
    axis = np.linspace(-1.0, 1.0, int(points_per_axis))
    error_input, error_rate_input = np.meshgrid(axis, axis, indexing='ij')
    output = np.empty(error_input.size)
    evaluate_batch(error_input.ravel(), error_rate_input.ravel(), table, output)
    return error_input, error_rate_input, output.reshape(error_input.shape)
