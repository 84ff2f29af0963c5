"""MATLAB .fis text exchange of the controller's FIS (Fuzzy Logic Toolbox file format 2.0).

``format_fis`` / ``write_fis`` write the FIS of ``fis`` (7 trimf terms per variable on [-1, 1],
MATLAB's Mamdani defaults) with a given rule table; ``parse_fis`` / ``read_fis`` read such a file
back and return its rule table. Parameters are written with the shortest digits that round-trip
exactly (MATLAB reads any precision); on import, trimf parameters within ``MF_TOLERANCE`` of the
design are accepted because MATLAB's own ``writefis`` rounds to 4 significant digits
(``[-1.333 -1 -0.6667]``). Files written by fuzzylite 6 (a ``#`` comment line, ``Version=6.0``,
parameters with 3 decimals, rule indices and weights as ``1.000``) and by Octave's
fuzzy-logic-toolkit read as well: full-line ``#`` / ``%`` comments are skipped, any numeric
Version is accepted (the format did not change), and integral numbers stand for term indices.
Anything this package cannot evaluate identically (other methods, membership functions, ranges,
rule weights, hedges, OR / NOT / don't-care antecedents) is rejected with the line number,
instead of being evaluated differently from MATLAB.

``rules_to_json`` / ``rules_from_json`` are the table's form on the graph: the controller node
answers its ``rules`` service with the table it runs, its SHA-256 and its phrase, and a client
reads the table from there instead of opening the controller's ``rules_file`` itself (a relative
path, another host or an edited file would give another table or none).
"""
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FuzzyControllerError
from .fis import (LITERAL_RULES, MF_PARAMETERS, N_TERMS, NO_RULE, TERMS, rules_sha256,
                  validate_rules)

MF_TOLERANCE = 5e-4
"""Largest accepted deviation of an imported trimf parameter from the design value."""
DEFAULT_NAME = 'ehas_fuzzy_pi'
DEFAULT_INPUT_NAMES = ('error', 'error_rate')
DEFAULT_OUTPUT_NAME = 'command_increment'

_SYSTEM_VALUES = {
    'Type': "'mamdani'",
    'Version': '2.0',
    'NumInputs': '2',
    'NumOutputs': '1',
    'AndMethod': "'min'",
    'OrMethod': "'max'",
    'ImpMethod': "'min'",
    'AggMethod': "'max'",
    'DefuzzMethod': "'centroid'",
}
_SYSTEM_KEYS = ('Name', 'Type', 'Version', 'NumInputs', 'NumOutputs', 'NumRules', 'AndMethod',
                'OrMethod', 'ImpMethod', 'AggMethod', 'DefuzzMethod')
_VARIABLE_SECTIONS = ('Input1', 'Input2', 'Output1')
_VARIABLE_KEYS = ('Name', 'Range', 'NumMFs') + tuple(f'MF{k + 1}' for k in range(N_TERMS))
_SECTIONS = ('System',) + _VARIABLE_SECTIONS + ('Rules',)
_QUOTED = re.compile(r"^'([^']*)'$")
_MF = re.compile(r"^'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[([^\]]*)\]$")
# Term indices as MATLAB writes them (``1``) or fuzzylite (``1.000``; a fraction is a hedge).
_INDEX = r'(-?\d+(?:\.\d*)?)'
_RULE = re.compile(rf'^{_INDEX}\s+{_INDEX}\s*,\s*{_INDEX}\s*\(\s*([^)]*?)\s*\)\s*:\s*{_INDEX}$')
_VERSION = re.compile(r'^\d+(\.\d+)*$')
_COMMENT = ('#', '%')
_NAME = re.compile(r"^[^'\n]+$")


@dataclass(frozen=True, eq=False)
class FisModel:
    """What a .fis file defines for this controller (compare ``rules`` with numpy, not ``==``).

    Attributes
    ----------
    name : str
        FIS name.
    input_names : tuple of str
        Names of Input1 (E) and Input2 (dE).
    output_name : str
        Name of Output1 (dU).
    rules : numpy.ndarray of int64, shape (7, 7)
        Rule table ``[error_term, error_rate_term]``; ``NO_RULE`` where the file has no rule.
    """

    name: str
    input_names: tuple
    output_name: str
    rules: np.ndarray


def _format_number(value):
    return np.format_float_positional(float(value), trim='-')


def _check_name(what, name):
    if not isinstance(name, str) or not _NAME.match(name):
        raise FuzzyControllerError(
            f'{what}: value {name!r} is not allowed; expected a non-empty string without quotes '
            f'or line breaks')
    return name


def format_fis(rules=LITERAL_RULES, name=DEFAULT_NAME, input_names=DEFAULT_INPUT_NAMES,
               output_name=DEFAULT_OUTPUT_NAME):
    """The FIS as MATLAB .fis text.

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        Rule table; ``NO_RULE`` cells are omitted (NumRules counts the others).
    name : str
        FIS name.
    input_names : tuple of str
        Names of the E and dE inputs.
    output_name : str
        Name of the dU output.

    Returns
    -------
    str
        File content, '\\n' line ends.
    """
    table = validate_rules(rules)
    _check_name('format_fis name', name)
    if not isinstance(input_names, (tuple, list)) or len(input_names) != 2:
        raise FuzzyControllerError(
            f'format_fis input_names: value {input_names!r} is not allowed; expected two names')
    variables = [_check_name('format_fis input_names', n) for n in input_names]
    variables.append(_check_name('format_fis output_name', output_name))
    rule_lines = [f'{i + 1} {j + 1}, {table[i, j] + 1} (1) : 1'
                  for i in range(N_TERMS) for j in range(N_TERMS) if table[i, j] != NO_RULE]
    lines = ['[System]', f"Name='{name}'"]
    for key in _SYSTEM_KEYS[1:]:
        lines.append(f'{key}={len(rule_lines) if key == "NumRules" else _SYSTEM_VALUES[key]}')
    for section, variable in zip(_VARIABLE_SECTIONS, variables):
        lines += ['', f'[{section}]', f"Name='{variable}'", 'Range=[-1 1]', f'NumMFs={N_TERMS}']
        for k, term in enumerate(TERMS):
            params = ' '.join(_format_number(p) for p in MF_PARAMETERS[k])
            lines.append(f"MF{k + 1}='{term}':'trimf',[{params}]")
    lines += ['', '[Rules]'] + rule_lines
    return '\n'.join(lines) + '\n'


def write_fis(path, rules=LITERAL_RULES, name=DEFAULT_NAME, input_names=DEFAULT_INPUT_NAMES,
              output_name=DEFAULT_OUTPUT_NAME):
    """Write ``format_fis(...)`` to ``path`` (see ``format_fis`` for the parameters)."""
    Path(path).write_text(format_fis(rules, name, input_names, output_name), encoding='ascii')


def _fail(source, line, message):
    raise FuzzyControllerError(f'{source}:{line}: {message}')


def _split_sections(text, source):
    sections = {}
    current = None
    for line_number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith(_COMMENT):
            continue
        header = re.match(r'^\[(.*)\]$', line)
        if header:
            current = header.group(1)
            if current not in _SECTIONS:
                _fail(source, line_number,
                      f'section [{current}] is not allowed; expected one of '
                      + ', '.join(f'[{s}]' for s in _SECTIONS))
            if current in sections:
                _fail(source, line_number, f'section [{current}] appears twice')
            sections[current] = (line_number, [])
            continue
        if current is None:
            _fail(source, line_number, f'{line!r} before the first section; expected [System]')
        sections[current][1].append((line_number, line))
    for section in _SECTIONS:
        if section not in sections:
            _fail(source, len(text.splitlines()), f'section [{section}] is missing')
    return sections


def _key_values(section, header_line, lines, keys, source):
    values = {}
    for line_number, line in lines:
        match = re.match(r'^(\w+)\s*=\s*(.*)$', line)
        if not match:
            _fail(source, line_number, f'[{section}] line {line!r} is not allowed; expected Key=value')
        key, value = match.groups()
        if key not in keys:
            _fail(source, line_number,
                  f'[{section}] key {key!r} is not allowed; expected one of {", ".join(keys)}')
        if key in values:
            _fail(source, line_number, f'[{section}] key {key!r} appears twice')
        values[key] = (line_number, value.strip())
    for key in keys:
        if key not in values:
            _fail(source, header_line, f'[{section}] key {key!r} is missing')
    return values


def _quoted(section, key, entry, source):
    line_number, value = entry
    match = _QUOTED.match(value)
    if not match or not match.group(1):
        _fail(source, line_number,
              f'[{section}] {key}={value} is not allowed; expected a non-empty quoted string')
    return match.group(1)


def _numbers(section, key, line_number, text, source):
    try:
        return [float(token) for token in text.replace(',', ' ').split()]
    except ValueError:
        _fail(source, line_number, f'[{section}] {key}: [{text}] is not allowed; expected numbers')


def _parse_variable(section, header_line, lines, source):
    values = _key_values(section, header_line, lines, _VARIABLE_KEYS, source)
    name = _quoted(section, 'Name', values['Name'], source)
    line_number, value = values['Range']
    bounds = _numbers(section, 'Range', line_number, value.strip('[]'), source)
    if not (value.startswith('[') and value.endswith(']')) or bounds != [-1.0, 1.0]:
        _fail(source, line_number, f'[{section}] Range={value} is not allowed; expected [-1 1]')
    line_number, value = values['NumMFs']
    if value != str(N_TERMS):
        _fail(source, line_number, f'[{section}] NumMFs={value} is not allowed; expected {N_TERMS}')
    for k in range(N_TERMS):
        key = f'MF{k + 1}'
        line_number, value = values[key]
        match = _MF.match(value)
        if not match:
            _fail(source, line_number,
                  f"[{section}] {key}={value} is not allowed; expected 'name':'trimf',[a b c]")
        _, kind, params_text = match.groups()
        if kind != 'trimf':
            _fail(source, line_number,
                  f"[{section}] {key} type {kind!r} is not allowed; expected 'trimf'")
        params = _numbers(section, key, line_number, params_text, source)
        design = MF_PARAMETERS[k]
        if len(params) != 3 or np.max(np.abs(np.subtract(params, design))) > MF_TOLERANCE:
            expected = ' '.join(f'{p:.4g}' for p in design)
            _fail(source, line_number,
                  f'[{section}] {key} parameters [{params_text}] are not allowed; expected '
                  f'[{expected}] (term {TERMS[k]}) within {MF_TOLERANCE:g}')
    return name


def _parse_rules(lines, declared, source):
    table = np.full((N_TERMS, N_TERMS), NO_RULE, dtype=np.int64)
    seen = np.zeros((N_TERMS, N_TERMS), dtype=bool)
    for line_number, line in lines:
        match = _RULE.match(line)
        if not match:
            _fail(source, line_number,
                  f"rule {line!r} is not allowed; expected 'E dE, dU (weight) : connection' "
                  f"such as '1 1, 1 (1) : 1'")
        *indices, weight, connection = match.groups()
        indices.append(connection)
        for label, value in zip(('Input1', 'Input2', 'Output1', 'connection'), indices):
            if not float(value).is_integer():
                _fail(source, line_number,
                      f'rule {line!r}: {label} {value} is not allowed; expected an integer '
                      '(fuzzylite writes hedges such as "very" as fractions: not supported)')
        error_term, rate_term, output_term, connection = (str(int(float(value)))
                                                           for value in indices)
        for label, value in (('Input1', error_term), ('Input2', rate_term)):
            if not 1 <= int(value) <= N_TERMS:
                _fail(source, line_number,
                      f'rule {line!r}: {label} term {value} is not allowed; expected 1..{N_TERMS} '
                      f'(don\'t-care 0 and NOT -k are not supported)')
        if not 0 <= int(output_term) <= N_TERMS:
            _fail(source, line_number,
                  f'rule {line!r}: Output1 term {output_term} is not allowed; expected '
                  f'0..{N_TERMS} (0 = no output; NOT -k is not supported)')
        try:
            weight_value = float(weight)
        except ValueError:
            weight_value = None
        if weight_value != 1.0:
            _fail(source, line_number,
                  f'rule {line!r}: weight ({weight}) is not allowed; expected (1)')
        if connection != '1':
            _fail(source, line_number,
                  f'rule {line!r}: connection {connection} is not allowed; expected 1 (AND)')
        i, j = int(error_term) - 1, int(rate_term) - 1
        if seen[i, j]:
            _fail(source, line_number,
                  f'rule {line!r}: a second rule for E={TERMS[i]}, dE={TERMS[j]} is not allowed')
        seen[i, j] = True
        table[i, j] = int(output_term) - 1 if int(output_term) else NO_RULE
    if len(lines) != declared[1]:
        _fail(source, declared[0],
              f'NumRules={declared[1]} does not match the {len(lines)} rule lines in [Rules]')
    return table


def parse_fis(text, source='<string>'):
    """Read MATLAB .fis text describing this controller's FIS.

    Parameters
    ----------
    text : str
        File content.
    source : str
        Name used in error messages (file path).

    Returns
    -------
    FisModel
        Names and rule table.

    Raises
    ------
    FuzzyControllerError
        ``source:line: problem`` for the first malformed or unsupported line.
    """
    sections = _split_sections(text, source)
    header_line, lines = sections['System']
    system = _key_values('System', header_line, lines, _SYSTEM_KEYS, source)
    name = _quoted('System', 'Name', system['Name'], source)
    for key, expected in _SYSTEM_VALUES.items():
        line_number, value = system[key]
        if key == 'Version':
            if not _VERSION.match(value):
                _fail(source, line_number, f'[System] Version={value} is not allowed; expected a '
                      'version number such as 2.0 (MATLAB) or 6.0 (fuzzylite)')
        elif value != expected:
            _fail(source, line_number, f'[System] {key}={value} is not allowed; expected {expected}')
    line_number, value = system['NumRules']
    if not re.fullmatch(r'\d+', value):
        _fail(source, line_number, f'[System] NumRules={value} is not allowed; expected an integer')
    variable_names = [_parse_variable(section, *sections[section], source)
                      for section in _VARIABLE_SECTIONS]
    rules = _parse_rules(sections['Rules'][1], (line_number, int(value)), source)
    rules.setflags(write=False)
    return FisModel(name=name, input_names=tuple(variable_names[:2]),
                    output_name=variable_names[2], rules=rules)


def read_fis(path):
    """``parse_fis`` of the file at ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        .fis file.

    Returns
    -------
    FisModel
        Names and rule table.

    Raises
    ------
    FuzzyControllerError
        If the file cannot be read or is malformed (message ``path:line: problem``).
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise FuzzyControllerError(f'{path}: cannot be read as a .fis text file ({exc})') from exc
    return parse_fis(text, source=str(path))


def rules_to_json(rules, rule_base):
    """The JSON text of a running rule table: ``{"sha256", "rules", "rule_base"}``.

    Parameters
    ----------
    rules : array_like of int, shape (7, 7)
        The table (``validate_rules`` is applied).
    rule_base : str
        Where it came from, as ``ControllerSettings.rule_base`` says it.

    Returns
    -------
    str
    """
    table = validate_rules(rules)
    return json.dumps({'sha256': rules_sha256(table), 'rules': table.tolist(),
                       'rule_base': rule_base})


def rules_from_json(text, source='rules'):
    """Read :func:`rules_to_json`'s text back; check that the table matches its hash.

    Parameters
    ----------
    text : str
    source : str
        Where the text came from (e.g. the service's full name), for messages.

    Returns
    -------
    rules : numpy.ndarray of int64, shape (7, 7)
    sha256 : str
    rule_base : str

    Raises
    ------
    FuzzyControllerError
        If the text is not such a document, the table is not a valid rule table or its hash
        differs from ``sha256``.
    """
    try:
        document = json.loads(text)
        table = validate_rules(np.asarray(document['rules']))
        sha256, rule_base = document['sha256'], document['rule_base']
    except (ValueError, TypeError, KeyError, FuzzyControllerError) as error:
        raise FuzzyControllerError(f'{source}: {text!r:.80} is not allowed ({error}); expected '
                                   '{"sha256": ..., "rules": 7 x 7 term indices, "rule_base": '
                                   '...}') from None
    if sha256 != rules_sha256(table):
        raise FuzzyControllerError(f'{source}: sha256 {sha256!r} is not the hash of the table '
                                   f'sent with it ({rules_sha256(table)})')
    return table, sha256, rule_base
