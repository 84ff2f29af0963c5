"""The one parameter-file module: sections, rcl's wildcards, dotted names, precedence, writing."""
import yaml

from ehas_graph import parameter_files


def test_split_node_names_and_wildcards_apply_as_in_rcl():
    document = {'/**': {'ros__parameters': {'a': 1}},
                'g1': {'plant': {'ros__parameters': {'b': 2}}},
                '/g1/*': {'ros__parameters': {'c': 3}}}
    assert [pattern for pattern, _ in parameter_files.sections(document)] == [
        '/**', '/g1/plant', '/g1/*']
    assert parameter_files.section_applies('/**', '/g1/plant')
    assert parameter_files.section_applies('/g1/*', '/g1/plant')
    assert not parameter_files.section_applies('/g1/*', '/g1/x/plant')
    assert not parameter_files.section_applies('/g1/plant', '/plant')
    assert parameter_files.parameters_for(document, 'g1/plant') == {'a': 1, 'b': 2, 'c': 3}
    assert parameter_files.parameters_for(document, '/plant') == {'a': 1}
    assert parameter_files.parameters_for({'/x': {'ros__parameters': {}}}, '/plant') is None


def test_later_sections_win_and_nested_names_are_dotted():
    document = {'/**': {'ros__parameters': {'gain': 1.0, 'limits': {'low': -1, 'high': 1}}},
                '/controller': {'ros__parameters': {'gain': 2.0}}}
    assert parameter_files.parameters_for(document, '/controller') == {
        'gain': 2.0, 'limits.low': -1, 'limits.high': 1}


def test_dump_writes_what_the_reader_reads_back():
    values = {'error_gain': 4898.6, 'limits.high': 1, 'mode': 'sim'}
    text = parameter_files.dump('/**', values)
    document = yaml.safe_load(text)
    assert document == {'/**': {'ros__parameters': {'error_gain': 4898.6, 'limits': {'high': 1},
                                                    'mode': 'sim'}}}
    assert parameter_files.parameters_for(document, '/any/node') == values
    assert parameter_files.nest(parameter_files.flatten(document['/**']['ros__parameters'])) == \
        document['/**']['ros__parameters']


def test_load_types_plain_scalars_as_rcl_does():
    document = parameter_files.load('/**:\n  ros__parameters:\n'
                                    '    x0: 8e-5\n    mask: 0x10\n    octal: 010\n'
                                    '    flag: on\n    short: y\n    quoted: "on"\n'
                                    '    tagged: !!str 12\n    big: .inf\n    hex_float: 0x1p3\n'
                                    '    word: hello\n    gains: [1.5, 2.0]\n    negative: -5\n')
    assert document['/**']['ros__parameters'] == {
        'x0': 8e-5, 'mask': 16, 'octal': 8, 'flag': True, 'short': True, 'quoted': 'on',
        'tagged': '12', 'big': float('inf'), 'hex_float': 8.0, 'word': 'hello',
        'gains': [1.5, 2.0], 'negative': -5}
    assert parameter_files.load('') is None
    # PyYAML's own reading differs: this is why the launch files split files with load.
    assert yaml.safe_load('x0: 8e-5\nshort: y\n') == {'x0': '8e-5', 'short': 'y'}


def test_dump_quotes_strings_rcl_would_read_as_other_types():
    values = {'scenario': 'y', 'label': '8e-5', 'hex': '0x10', 'mode': 'sim', 'x0': 8e-5,
              'armed': True}
    text = parameter_files.dump('/**', values)
    assert "scenario: 'y'" in text and "label: '8e-5'" in text and 'mode: sim' in text
    assert parameter_files.parameters_for(parameter_files.load(text), '/plant') == values
