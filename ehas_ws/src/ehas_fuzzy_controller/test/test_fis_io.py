"""MATLAB .fis export / import: exact syntax, round trip, MATLAB-rounded parameters, bad files."""
import re

import numpy as np
import pytest

from ehas_fuzzy_controller import fis, fis_io
from ehas_fuzzy_controller.errors import FuzzyControllerError


def test_export_uses_the_matlab_syntax():
    text = fis_io.format_fis(fis.LITERAL_RULES, name='excavator_boom')
    lines = text.splitlines()
    assert lines[:12] == [
        '[System]', "Name='excavator_boom'", "Type='mamdani'", 'Version=2.0', 'NumInputs=2',
        'NumOutputs=1', 'NumRules=49', "AndMethod='min'", "OrMethod='max'", "ImpMethod='min'",
        "AggMethod='max'", "DefuzzMethod='centroid'"]
    for section in ('[Input1]', '[Input2]', '[Output1]'):
        start = lines.index(section)
        assert lines[start + 2:start + 4] == ['Range=[-1 1]', 'NumMFs=7']
        mf = lines[start + 4:start + 11]
        assert mf[0] == "MF1='NB':'trimf',[-1.3333333333333333 -1 -0.6666666666666666]"
        assert mf[3] == "MF4='Z':'trimf',[-0.3333333333333333 0 0.3333333333333333]"
        assert [re.match(r"MF(\d)='(\w+)'", line).groups() for line in mf] == [
            (str(k + 1), name) for k, name in enumerate(fis.TERMS)]
    rules = lines[lines.index('[Rules]') + 1:]
    assert len(rules) == 49
    assert rules[0] == '1 1, 1 (1) : 1'           # (NB, NB) -> NB
    assert rules[2] == '1 3, 1 (1) : 1'           # (NB, NS) -> NB, the asymmetric cell
    assert rules[48] == '7 7, 7 (1) : 1'
    assert '1 3, 2 (1) : 1' in fis_io.format_fis(fis.ODD_SYMMETRIC_RULES)


@pytest.mark.parametrize('table_name', sorted(fis.RULE_TABLES))
def test_round_trip_through_a_file(tmp_path, table_name):
    path = tmp_path / 'flc.fis'
    fis_io.write_fis(path, fis.RULE_TABLES[table_name], name='boom',
                     input_names=('e', 'de'), output_name='du')
    model = fis_io.read_fis(path)
    assert model.name == 'boom' and model.input_names == ('e', 'de') and model.output_name == 'du'
    assert np.array_equal(model.rules, fis.RULE_TABLES[table_name])
    assert model.rules.dtype == np.int64
    assert fis_io.format_fis(model.rules, 'boom', ('e', 'de'), 'du') == path.read_text()


def test_round_trip_of_a_table_with_gaps():
    rules = fis.LITERAL_RULES.copy()
    rules[0, :3] = fis.NO_RULE
    text = fis_io.format_fis(rules)
    assert 'NumRules=46' in text
    assert np.array_equal(fis_io.parse_fis(text).rules, rules)


def matlab_rounded(text):
    """The same file as MATLAB's writefis prints it (4 significant digits)."""
    def shorten(match):
        return '[' + ' '.join(f'{float(v):.4g}' for v in match.group(1).split()) + ']'
    return re.sub(r"\[([-0-9. ]+)\]$", shorten, text, flags=re.MULTILINE)


def test_import_accepts_matlab_four_digit_parameters_and_no_output_rules():
    text = matlab_rounded(fis_io.format_fis())
    assert "MF1='NB':'trimf',[-1.333 -1 -0.6667]" in text
    text = text.replace('4 4, 4 (1) : 1', '4 4, 0 (1) : 1')
    rules = fis_io.parse_fis(text).rules
    expected = fis.LITERAL_RULES.copy()
    expected[3, 3] = fis.NO_RULE
    assert np.array_equal(rules, expected)


def fuzzylite6(text):
    """The same file as fuzzylite 6's FisExporter writes it: a comment line, Version=6.0, every
    number with 3 decimals, rule indices and weights included (``1.000 1.000 , 1.000 (1.000) : 1``)."""
    def three_decimals(match):
        return '[' + ' '.join(f'{float(v):.3f}' for v in match.group(1).split()) + ']'
    def rule(match):
        e, de, du, weight, connection = match.groups()
        return f'{int(e):.3f} {int(de):.3f} , {int(du):.3f} ({float(weight):.3f}) : {connection}'
    text = re.sub(r"\[([-0-9. ]+)\]$", three_decimals, text, flags=re.MULTILINE)
    text = re.sub(r'^(\d+) (\d+), (\d+) \((\d+)\) : (\d+)$', rule, text, flags=re.MULTILINE)
    return ('#Code automatically generated with fuzzylite 6.0.\n\n'
            + text.replace('Version=2.0', 'Version=6.0'))


def octave(text):
    """The same file as Octave's fuzzy-logic-toolkit writefis prints it (15 significant digits,
    a % comment)."""
    def digits(match):
        return '[' + ' '.join(f'{float(v):.15g}' for v in match.group(1).split()) + ']'
    return '% written by writefis\n' + re.sub(r"\[([-0-9. ]+)\]$", digits, text, flags=re.MULTILINE)


@pytest.mark.parametrize('table_name', sorted(fis.RULE_TABLES))
def test_import_accepts_fuzzylite6_and_octave_files(table_name):
    table = fis.RULE_TABLES[table_name]
    text = fuzzylite6(fis_io.format_fis(table))
    assert "MF1='NB':'trimf',[-1.333 -1.000 -0.667]" in text
    assert '1.000 1.000 , 1.000 (1.000) : 1' in text and 'Version=6.0' in text
    assert np.array_equal(fis_io.parse_fis(text).rules, table)
    assert np.array_equal(fis_io.parse_fis(octave(fis_io.format_fis(table))).rules, table)
    # A hedge ("very" NB is 1.2 in fuzzylite's files) cannot be evaluated here: named by line.
    hedged = text.replace('1.000 1.000 , 1.000', '1.200 1.000 , 1.000', 1)
    with pytest.raises(FuzzyControllerError) as raised:
        fis_io.parse_fis(hedged, source='fl.fis')
    assert str(raised.value).startswith(f'fl.fis:{line_of(hedged, "1.200 1.000")}: ')
    assert 'Input1 1.200 is not allowed; expected an integer' in str(raised.value)


def line_of(text, fragment):
    return next(n for n, line in enumerate(text.splitlines(), start=1) if fragment in line)


GOOD = fis_io.format_fis()


@pytest.mark.parametrize('old, new, at, message', [
    ("Type='mamdani'", "Type='sugeno'", "Type=", "Type='sugeno' is not allowed"),
    ("DefuzzMethod='centroid'", "DefuzzMethod='bisector'", 'Defuzz', 'expected \'centroid\''),
    ("AggMethod='max'", "AggMethod='sum'", 'AggMethod', "AggMethod='sum'"),
    ('NumInputs=2', 'NumInputs=3', 'NumInputs', 'NumInputs=3'),
    ('NumRules=49', 'NumRules=48', 'NumRules', 'does not match the 49 rule lines'),
    ('NumRules=49', 'NumRules=many', 'NumRules', 'expected an integer'),
    ("Version=2.0", "Colour=2.0", 'Colour', "key 'Colour' is not allowed"),
    ("Version=2.0", "Version=two", 'Version=two', "Version=two is not allowed; expected a version number"),
    ("Name='error'", "Name=error", "Name=error", 'expected a non-empty quoted string'),
    ('Range=[-1 1]', 'Range=[0 10]', 'Range=[0 10]', 'expected [-1 1]'),
    ('NumMFs=7', 'NumMFs=5', 'NumMFs=5', 'expected 7'),
    ("MF2='NM':'trimf'", "MF2='NM':'gaussmf'", 'gaussmf', "type 'gaussmf' is not allowed"),
    ("MF1='NB':'trimf',[-1.3333333333333333 -1", "MF1='NB':'trimf',[-1.3 -1", '[-1.3 -1',
     'term NB'),
    ("MF3='NS':'trimf',[", "MF3='NS':'trimf',[x ", '[x ', 'expected numbers'),
    ("MF4='Z':'trimf'", "MF4='Z'", "MF4='Z',", "expected 'name':'trimf',[a b c]"),
    ('1 1, 1 (1) : 1', '1 1, 1 (0.5) : 1', '(0.5)', 'weight (0.5) is not allowed'),
    ('1 2, 1 (1) : 1', '1 2, 1 (1) : 2', '1 2, 1 (1) : 2', 'connection 2 is not allowed'),
    ('1 3, 1 (1) : 1', '0 3, 1 (1) : 1', '0 3, 1', "don't-care 0"),
    ('1 4, 2 (1) : 1', '1 -4, 2 (1) : 1', '1 -4', 'Input2 term -4 is not allowed'),
    ('1 5, 3 (1) : 1', '1 5, 8 (1) : 1', '1 5, 8', 'Output1 term 8 is not allowed'),
    ('1 6, 3 (1) : 1', '1 1, 3 (1) : 1', '1 1, 3', 'a second rule for E=NB, dE=NB'),
    ('1 7, 4 (1) : 1', '1 7 -> 4', '1 7 -> 4', 'expected \'E dE, dU (weight) : connection\''),
    ('[Input2]', '[Input3]', '[Input3]', 'section [Input3] is not allowed'),
])
def test_malformed_files_raise_with_the_line_number(old, new, at, message):
    assert old in GOOD
    text = GOOD.replace(old, new, 1)
    line = line_of(text, at)
    with pytest.raises(FuzzyControllerError) as raised:
        fis_io.parse_fis(text, source='boom.fis')
    assert str(raised.value).startswith(f'boom.fis:{line}: ')
    assert message in str(raised.value)


def test_structural_errors():
    with pytest.raises(FuzzyControllerError, match=r'section \[Rules\] is missing'):
        fis_io.parse_fis(GOOD[:GOOD.index('[Rules]')])
    with pytest.raises(FuzzyControllerError, match=r'<string>:1: .* before the first section'):
        fis_io.parse_fis('Name=x\n' + GOOD)
    with pytest.raises(FuzzyControllerError, match=r'section \[System\] appears twice'):
        fis_io.parse_fis(GOOD + '[System]\n')
    with pytest.raises(FuzzyControllerError, match=r"\[Output1\] key 'MF7' is missing"):
        fis_io.parse_fis(re.sub(r"MF7='PB'.*\n\n\[Rules\]", '\n[Rules]', GOOD))
    with pytest.raises(FuzzyControllerError, match=r"key 'NumMFs' appears twice"):
        fis_io.parse_fis(GOOD.replace('NumMFs=7', 'NumMFs=7\nNumMFs=7', 1))


def test_read_and_write_errors(tmp_path):
    with pytest.raises(FuzzyControllerError, match='cannot be read'):
        fis_io.read_fis(tmp_path / 'missing.fis')
    with pytest.raises(FuzzyControllerError, match='name'):
        fis_io.format_fis(name="it's")
    with pytest.raises(FuzzyControllerError, match='input_names'):
        fis_io.format_fis(input_names=('only_one',))
    with pytest.raises(FuzzyControllerError, match='rules'):
        fis_io.format_fis(np.zeros((7, 7)))


def test_fis_command_exports_and_imports(tmp_path, capsys):
    from ehas_fuzzy_controller import fis_cli

    path = tmp_path / 'odd.fis'
    assert fis_cli.main(['export', str(path), '--rule-table', 'odd_symmetric']) == 0
    assert np.array_equal(fis_io.read_fis(path).rules, fis.ODD_SYMMETRIC_RULES)
    foreign = tmp_path / 'fuzzylite.fis'
    foreign.write_text(fuzzylite6(fis_io.format_fis(fis.LITERAL_RULES)))
    capsys.readouterr()
    assert fis_cli.main(['import', str(foreign)]) == 0
    out = capsys.readouterr().out
    assert 'equals the literal table' in out and '49 rules' in out
    assert out.splitlines()[2].split() == ['NB'] + [fis.TERMS[k] for k in fis.LITERAL_RULES[0]]
    foreign.write_text(fuzzylite6(fis_io.format_fis()).replace('Version=6.0', 'Version=x'))
    assert fis_cli.main(['import', str(foreign)]) == 2
    assert capsys.readouterr().err.startswith(
        f'fis: {foreign}:6: [System] Version=x is not allowed; expected a version number')


def test_rules_json_round_trips_and_refuses_a_table_that_is_not_its_hash():
    import json
    from ehas_fuzzy_controller.fis_io import rules_from_json, rules_to_json
    text = rules_to_json(fis.ODD_SYMMETRIC_RULES, 'the phrase')
    table, sha256, rule_base = rules_from_json(text)
    np.testing.assert_array_equal(table, fis.ODD_SYMMETRIC_RULES)
    assert sha256 == fis.rules_sha256(fis.ODD_SYMMETRIC_RULES) and len(sha256) == 64
    assert rule_base == 'the phrase'
    assert sha256.startswith(fis.describe_rules(table).rsplit(' ', 1)[1])
    document = json.loads(text)
    document['rules'][0][0] = 6 - document['rules'][0][0]
    with pytest.raises(FuzzyControllerError, match="^/c/rules: sha256 '.*' is not the hash of "):
        rules_from_json(json.dumps(document), '/c/rules')
    with pytest.raises(FuzzyControllerError, match='^rules: .* is not allowed'):
        rules_from_json('{"sha256": "x"}')
