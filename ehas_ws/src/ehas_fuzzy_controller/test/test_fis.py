"""Fuzzy inference: Table 1 transcription, fast == reference, clipping, surface shape."""
import numpy as np
import pytest

from ehas_fuzzy_controller import fis
from ehas_fuzzy_controller.errors import FuzzyControllerError

# Table 1 exactly as printed: rows E = PB..NB, columns dE = PB, PM, PS, Z, NS, NM, NB.
PRINTED_ORDER = ('PB', 'PM', 'PS', 'Z', 'NS', 'NM', 'NB')
PRINTED_TABLE_1 = {
    'PB': 'PB PB PM PM PS PS Z',
    'PM': 'PB PM PM PS PS Z NS',
    'PS': 'PM PM PS PS Z NS NS',
    'Z': 'PM PS PS Z NS NS NM',
    'NS': 'PS PS Z NS NS NM NB',
    'NM': 'PS Z NS NS NM NB NB',
    'NB': 'Z NS NS NM NB NB NB',
}
ASYMMETRIC_CELLS = {('NB', 'NS'), ('NM', 'NM'), ('NS', 'NB')}
TOLERANCE = 1e-12


def term(name):
    return fis.TERMS.index(name)


def test_literal_rules_equal_all_49_printed_cells():
    assert fis.LITERAL_RULES.dtype == np.int64 and fis.LITERAL_RULES.shape == (7, 7)
    checked = 0
    for error_name, row in PRINTED_TABLE_1.items():
        for rate_name, output_name in zip(PRINTED_ORDER, row.split()):
            assert fis.LITERAL_RULES[term(error_name), term(rate_name)] == term(output_name), (
                error_name, rate_name)
            checked += 1
    assert checked == 49


def mirror(i, j):
    return 6 - i, 6 - j


def test_odd_symmetric_table_is_odd_and_differs_from_table_1_in_the_three_cells():
    odd, literal = fis.ODD_SYMMETRIC_RULES, fis.LITERAL_RULES
    broken = set()
    for i in range(7):
        for j in range(7):
            assert odd[i, j] == 6 - odd[mirror(i, j)]
            if literal[i, j] != 6 - literal[mirror(i, j)]:
                broken.add(frozenset({(i, j), mirror(i, j)}))
    expected_pairs = {frozenset({(term(e), term(d)), mirror(term(e), term(d))})
                      for e, d in ASYMMETRIC_CELLS}
    assert broken == expected_pairs
    differing = {(fis.TERMS[i], fis.TERMS[j]) for i, j in np.argwhere(odd != literal)}
    assert differing == ASYMMETRIC_CELLS
    for e, d in ASYMMETRIC_CELLS:
        assert literal[term(e), term(d)] == term('NB') and odd[term(e), term(d)] == term('NM')


def test_rule_tables_are_read_only():
    with pytest.raises(ValueError):
        fis.LITERAL_RULES[0, 0] = 3


def special_inputs():
    """Corners, every breakpoint, one ulp either side of each, and points outside [-1, 1]."""
    points = [-5.0, -1.0 - 1e-9, 1.0 + 1e-9, 5.0, 1e-17, -1e-17, 0.5, -0.5]
    for breakpoint in fis.BREAKPOINTS:
        points += [breakpoint, np.nextafter(breakpoint, -2.0), np.nextafter(breakpoint, 2.0)]
    grid = np.array(points)
    error_input, error_rate_input = np.meshgrid(grid, grid)
    return error_input.ravel(), error_rate_input.ravel()


@pytest.mark.parametrize('table_name', sorted(fis.RULE_TABLES))
def test_fast_equals_reference_on_random_inputs_corners_and_breakpoints(table_name):
    rules = fis.RULE_TABLES[table_name]
    rng = np.random.default_rng(20130301)
    special_e, special_de = special_inputs()
    error_input = np.concatenate([rng.uniform(-1.2, 1.2, 100_000), special_e])
    error_rate_input = np.concatenate([rng.uniform(-1.2, 1.2, 100_000), special_de])
    fast = np.empty(error_input.size)
    fis.evaluate_batch(error_input, error_rate_input, rules, fast)
    reference = fis.evaluate_reference(error_input, error_rate_input, rules)
    assert np.max(np.abs(fast - reference)) <= TOLERANCE
    for n in range(0, error_input.size, 9973):
        assert fis.evaluate(error_input[n], error_rate_input[n], rules) == fast[n]


def test_fast_equals_reference_for_tables_with_gaps_and_weakly_fired_rules():
    rng = np.random.default_rng(7)
    for _ in range(20):
        rules = rng.integers(0, 7, (7, 7))
        rules[rng.random((7, 7)) < 0.7] = fis.NO_RULE
        error_input = rng.uniform(-1.1, 1.1, 4000)
        error_rate_input = rng.uniform(-1.1, 1.1, 4000)
        # Inputs a hair off a breakpoint fire some rules with strengths around 1e-14.
        error_input[:1000] = (rng.choice(fis.BREAKPOINTS, 1000)
                              + rng.normal(0.0, 1e-14, 1000))
        fast = np.empty(error_input.size)
        fis.evaluate_batch(error_input, error_rate_input, rules, fast)
        reference = fis.evaluate_reference(error_input, error_rate_input, rules)
        assert np.max(np.abs(fast - reference)) <= TOLERANCE


def test_no_rule_fires_gives_the_midpoint_of_the_output_range():
    rules = np.full((7, 7), fis.NO_RULE, dtype=np.int64)
    rules[term('PB'), term('PB')] = term('PB')
    for e, de in ((0.0, 0.0), (-1.0, 1.0), (0.5, 2.0 / 3.0)):
        assert fis.evaluate(e, de, rules) == 0.0
        assert fis.evaluate_reference(e, de, rules) == 0.0
    # The lone rule fires near (1, 1): the output is that term's clipped centroid, not 0.
    assert fis.evaluate(0.9, 0.9, rules) == pytest.approx(fis.evaluate_reference(0.9, 0.9, rules),
                                                          abs=TOLERANCE)
    assert fis.evaluate(0.9, 0.9, rules) > 0.8
    empty = np.full((7, 7), fis.NO_RULE, dtype=np.int64)
    assert fis.evaluate(0.3, -0.2, empty) == 0.0


def test_complete_table_always_fires_a_rule():
    # Overlapping terms sum to 1 on each input, so some cell has strength >= 0.5.
    grid = np.linspace(-1.0, 1.0, 301)
    grades = fis.membership_grades(grid)
    assert np.allclose(grades.sum(axis=1), 1.0, atol=1e-15)
    assert np.all(grades.max(axis=1) >= 0.5)


def test_outer_terms_are_full_triangles_centred_on_the_edge():
    grades = fis.membership_grades(np.array([-1.0, -1.0 - 1.0 / 6.0, 1.0, 1.0 + 1.0 / 6.0]))
    assert grades[0, 0] == 1.0 and grades[2, 6] == 1.0
    assert grades[1, 0] == pytest.approx(0.5) and grades[3, 6] == pytest.approx(0.5)
    np.testing.assert_allclose(fis.MF_PARAMETERS[0], [-4.0 / 3.0, -1.0, -2.0 / 3.0])
    np.testing.assert_allclose(fis.TERM_CENTRES, np.linspace(-1.0, 1.0, 7), atol=1e-15)


def test_inputs_outside_the_universe_are_clipped():
    rules = fis.LITERAL_RULES
    for e, de in ((5.0, -7.0), (1.5, 0.2), (-np.inf, np.inf), (-3.0, -1.0 - 1e-12)):
        clipped = (float(np.clip(e, -1, 1)), float(np.clip(de, -1, 1)))
        assert fis.evaluate(e, de, rules) == fis.evaluate(*clipped, rules)
        assert fis.evaluate_reference(e, de, rules) == fis.evaluate_reference(*clipped, rules)


def test_nan_input_gives_nan():
    assert np.isnan(fis.evaluate(np.nan, 0.1, fis.LITERAL_RULES))
    assert np.isnan(fis.evaluate(0.1, np.nan, fis.LITERAL_RULES))
    assert np.isnan(fis.evaluate_reference(np.array([np.nan, 0.0]), 0.0)[0])


def largest_decrease(lines):
    """Largest fall below the running maximum along the rows of ``lines``."""
    return max(float(np.max(np.maximum.accumulate(line) - line)) for line in lines)


@pytest.mark.parametrize('table_name', sorted(fis.RULE_TABLES))
def test_surface_monotonicity_and_its_plateau_ripple(table_name):
    rules = fis.RULE_TABLES[table_name]
    # At the 7x7 cell centres the surface is the consequent centroid: non-decreasing in E and
    # in dE because both tables are.
    _, _, centres = fis.control_surface(rules, 7)
    assert np.min(np.diff(centres, axis=0)) >= -TOLERANCE
    assert np.min(np.diff(centres, axis=1)) >= -TOLERANCE
    # Between centres max-min-centroid inference is NOT monotone where neighbouring cells share
    # a consequent (plateaus): the surface dips by up to 0.0315 (3.5 % of its 0.895 range) near
    # the corners, and by 1.8e-4 along dE = 0 / E = 0. MATLAB gives the same numbers.
    error_input, error_rate_input, output = fis.control_surface(rules, 601)
    along_error = largest_decrease(output.T)
    along_error_rate = largest_decrease(output)
    assert along_error == pytest.approx(0.031533128284, abs=1e-9)
    assert along_error_rate == pytest.approx(0.031533128284, abs=1e-9)
    assert largest_decrease(output[:, 300][None, :]) == pytest.approx(1.7534246575e-4, rel=1e-6)
    # What the loop needs holds everywhere: dU has the sign of E + dE and vanishes on E = -dE.
    balance = error_input + error_rate_input
    assert np.all(output[balance > 1e-9] > 0.0)
    assert np.all(output[balance < -1e-9] < 0.0)
    assert np.max(np.abs(output[np.abs(balance) < 1e-12])) <= TOLERANCE


def test_asymmetry_effect_on_the_surface():
    literal, odd = fis.LITERAL_RULES, fis.ODD_SYMMETRIC_RULES
    # At the cell centres the surface is the consequent's centroid on the 101-point grid:
    # PM -> 0.66653, NM -> -0.66653, and the truncated outer NB -> -0.89538.
    for e, de in ((1.0, 1.0 / 3.0), (2.0 / 3.0, 2.0 / 3.0), (1.0 / 3.0, 1.0)):
        assert fis.evaluate(e, de, literal) == pytest.approx(0.6665306122449, abs=1e-12)
        assert fis.evaluate(-e, -de, literal) == pytest.approx(-0.8953846153846, abs=1e-12)
        assert fis.evaluate(-e, -de, odd) == pytest.approx(-0.6665306122449, abs=1e-12)
    error_input, error_rate_input, literal_surface = fis.control_surface(literal, 121)
    _, _, odd_surface = fis.control_surface(odd, 121)
    np.testing.assert_allclose(odd_surface + odd_surface[::-1, ::-1], 0.0, atol=TOLERANCE)
    defect = literal_surface + literal_surface[::-1, ::-1]
    worst = np.unravel_index(np.argmax(np.abs(defect)), defect.shape)
    assert abs(defect[worst]) == pytest.approx(0.8953846153846 - 0.6665306122449, abs=1e-9)
    # The asymmetry lives on the anti-diagonal E + dE = -4/3 (and its mirror) only.
    on_band = np.abs(np.abs(error_input + error_rate_input) - 4.0 / 3.0) < 2.0 / 3.0 + 1e-9
    assert np.all(np.abs(defect[~on_band]) <= TOLERANCE)
    assert literal_surface.min() == pytest.approx(-0.8953846153846, abs=1e-12)
    assert literal_surface.max() == pytest.approx(0.8953846153846, abs=1e-12)


def test_secant_slope_at_origin_matches_the_prototype_figure():
    # The prototype's 1.524 is the secant over h = 1e-3: 25.5 / (16.68 + 48 h) on the grid.
    h = 1e-3
    assert fis.evaluate(h, 0.0, fis.LITERAL_RULES) / h == pytest.approx(25.5 / (16.68 + 48 * h),
                                                                        rel=1e-12)
    assert round(fis.evaluate(0.0, h, fis.LITERAL_RULES) / h, 3) == 1.524


@pytest.mark.parametrize('rules, fragment', [
    (np.zeros((7, 6), dtype=np.int64), 'shape (7, 6)'),
    (np.zeros((7, 7)), 'dtype float64'),
    (np.zeros((7, 7), dtype=bool), 'dtype bool'),
    (np.full((7, 7), 7, dtype=np.int64), 'value 7'),
    (np.full((7, 7), -2, dtype=np.int64), 'value -2'),
])
def test_bad_rule_tables_raise(rules, fragment):
    with pytest.raises(FuzzyControllerError, match=fragment.replace('(', r'\(').replace(')', r'\)')):
        fis.validate_rules(rules)


def test_control_surface_rejects_bad_grid():
    with pytest.raises(FuzzyControllerError, match='points_per_axis'):
        fis.control_surface(fis.LITERAL_RULES, 1)


# Largest |dU difference| to our (MATLAB's) centroid on a 201 x 201 grid of (E, dE) in [-1, 1]^2
# of fuzzylite 6, Octave and fuzzylite 7, and of MATLAB, fuzzylite 6 and Octave to the
# continuous centroid (fuzzylite 7's 1000 midpoints are within 4e-6 of a 200 001-point trapz
# integral at the worst inputs), measured; docs/controller.md quotes them.
OTHER_CENTROIDS = {'literal': ((0.0111036912, 0.0099923493, 0.0104928019),
                               (0.0105, 0.00088, 0.00116)),
                   'odd_symmetric': ((0.0080924773, 0.0076247049, 0.0077996796),
                                     (0.0078, 0.00046, 0.00041))}


def _midpoint_centroid(error, rate, table, resolution):
    """fuzzylite's Centroid: the midpoint rule with ``resolution`` points on [-1, 1]."""
    midpoints = -1.0 + (np.arange(resolution) + 0.5) * (2.0 / resolution)
    out = np.empty(error.size)
    for start in range(0, error.size, 5000):   # bounded memory at 1000 points
        chunk = slice(start, start + 5000)
        grades = fis.aggregated_output(error[chunk], rate[chunk], table, midpoints)
        out[chunk] = grades @ midpoints / grades.sum(axis=1)
    return out


@pytest.mark.parametrize('table_name', sorted(OTHER_CENTROIDS))
def test_centroids_of_fuzzylite_and_octave_differ_from_matlab_by_the_documented_amount(
        table_name):
    table = fis.RULE_TABLES[table_name]
    grid = np.linspace(-1.0, 1.0, 201)
    error, rate = (axis.ravel() for axis in np.meshgrid(grid, grid, indexing='ij'))
    matlab = fis.evaluate_reference(error, rate, table)
    # aggregated_output on MATLAB's 101 points is what evaluate_reference sums.
    points = fis.OUTPUT_POINTS
    grades = fis.aggregated_output(error, rate, table, points)
    np.testing.assert_allclose(matlab, grades @ points / grades.sum(axis=1), rtol=0, atol=1e-15)
    # fuzzylite 6 Centroid: resolution 100; fuzzylite 7: 1000.
    fuzzylite6 = _midpoint_centroid(error, rate, table, 100)
    fuzzylite7 = _midpoint_centroid(error, rate, table, 1000)
    # Octave fuzzy-logic-toolkit defuzz 'centroid': trapz over evalfis' 101 points.
    octave = (np.trapezoid(grades * points, points, axis=1)
              / np.trapezoid(grades, points, axis=1))
    to_matlab, to_continuous = OTHER_CENTROIDS[table_name]
    measured = tuple(np.max(np.abs(other - matlab)) for other in (fuzzylite6, octave, fuzzylite7))
    assert measured == pytest.approx(to_matlab, abs=1e-9)
    measured = tuple(np.max(np.abs(other - fuzzylite7)) for other in (matlab, fuzzylite6, octave))
    assert measured == pytest.approx(to_continuous, abs=1e-5)
