"""The nodes' config YAML files hold the cores' defaults, so a graph started from them runs the
same episode as the ROS-free code (the tuner's batch evaluator, docs/results.md)."""
import dataclasses

import yaml

from ehas_load_profile.scenario import ExcavatorScenario
from ehas_plant.parameters import PlantParameters
from ehas_bringup import launcher


def node_parameters(package, stem):
    with open(launcher.config_file(package, stem), encoding='utf-8') as stream:
        return yaml.safe_load(stream)['/**']['ros__parameters']


def differences(defaults, parameters):
    return {name: (value, parameters.get(name)) for name, value in defaults.items()
            if parameters.get(name) != value}


def test_load_profile_yaml_is_the_default_excavator_scenario():
    parameters = node_parameters('ehas_load_profile', 'load_profile_node')
    assert parameters['scenario'] == 'excavator'
    assert differences(dataclasses.asdict(ExcavatorScenario()), parameters) == {}


def test_plant_yaml_is_the_default_plant_starting_at_the_scenario_start():
    parameters = node_parameters('ehas_plant', 'plant_node')
    defaults = {field.name: getattr(PlantParameters(), field.name)
                for field in dataclasses.fields(PlantParameters)}
    assert differences(defaults, parameters) == {}
    scenario = ExcavatorScenario()
    assert parameters['initial_position'] == scenario.reference(0.0)
    assert parameters['episode_duration'] == scenario.duration
