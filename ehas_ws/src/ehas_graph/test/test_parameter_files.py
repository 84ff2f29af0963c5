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
