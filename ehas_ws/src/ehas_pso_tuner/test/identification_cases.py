"""Recordings for the identification tests and benchmark: the project's closed-loop episodes.

The fuzzy PI controller with its default gains runs the ``identification`` scenario against
the plant of :data:`TRUE_PLANT` (far from Table 2, not told to the identifier), or against the
reference driver's first-order cylinder, a model of another structure.
"""
import numpy as np

from ehas_fuzzy_controller.control_law import DEFAULT_GAINS, fuzzy_pi_step
from ehas_fuzzy_controller.fis import LITERAL_RULES
from ehas_load_profile.scenario import sample
from ehas_plant.driver_support import EmulatedCylinder
from ehas_plant.identification import Experiment
from ehas_plant.parameters import FRICTION_FIELDS, PlantParameters
from ehas_pso_tuner.episode import run_episode

PERIOD = 1e-3
TABLE2 = PlantParameters()
FRICTION = 1.5
#: X0 18.75 times Table 2, oil with air (0.6 beta), worn seals (1.5 x friction), a 1.25 ms loop.
TRUE_PLANT = TABLE2.replace(leakage_opening=150e-5, bulk_modulus=0.6e9, loop_delay=1.25e-3,
                            **{name: FRICTION * getattr(TABLE2, name) for name in FRICTION_FIELDS})
#: What identify() should find for TRUE_PLANT (friction_scale relative to Table 2).
TRUE_VALUES = {'leakage_opening': 150e-5, 'bulk_modulus': 0.6e9, 'friction_scale': FRICTION,
               'loop_delay': 1.25e-3}


def plant_recording(scenario, plant=TRUE_PLANT):
    """Closed-loop episode of ``plant`` on ``scenario`` (an ``EpisodeResult``)."""
    episode = run_episode(plant, DEFAULT_GAINS, scenario)
    assert episode.status == 'ok', episode.status
    return episode


def cylinder_experiment(scenario):
    """The reference driver's first-order cylinder under the same controller and scenario."""
    _, reference, load = sample(scenario, PERIOD)
    cylinder = EmulatedCylinder(position=reference[0])
    gains = DEFAULT_GAINS
    position, command = np.empty(reference.size), np.empty(reference.size)
    previous_error, previous_command = reference[0] - cylinder.position, 0.0
    for k in range(reference.size):
        position[k] = cylinder.position
        error = reference[k] - position[k]
        command[k] = fuzzy_pi_step(error, previous_error, previous_command, gains.error_gain,
                                   gains.error_rate_gain, gains.output_gain, gains.output_limit,
                                   PERIOD, LITERAL_RULES)
        previous_error, previous_command = error, command[k]
        cylinder.advance(command[k], PERIOD)
    return Experiment(PERIOD, command, load, position, name='first-order cylinder')


def relative_errors(estimates):
    """Estimate minus truth per parameter: relative for the continuous ones, in s for the
    loop delay."""
    return {name: (estimates[name] - truth if name == 'loop_delay' else
                   estimates[name] / truth - 1.0) for name, truth in TRUE_VALUES.items()}
