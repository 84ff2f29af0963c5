"""The realtime plant node's tick record (actuator/diagnostics): what each tick integrated, enough
to step the model from one published state to the next bit for bit, as the replay of
scripts/identify does on a realtime log (docs/identification.md)."""
import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.parameter import Parameter  # noqa: E402

from ehas_graph.messages import JointStateLayout  # noqa: E402
from ehas_plant import model  # noqa: E402
from ehas_plant.plant_node import DIAGNOSTICS, TICK_DIAGNOSTICS, PlantNode  # noqa: E402


def test_the_realtime_plant_records_what_each_tick_integrated(context):
    """Realtime actuator/diagnostics end with the tick's number, wall time, substeps, command
    and load: enough to step the model from one published state to the next, bit for bit (the
    replay of scripts/identify on a realtime log)."""
    plant = PlantNode(context=context, parameter_overrides=[
        Parameter('time_mode', value='realtime'), Parameter('diagnostics_decimation', value=1)])
    try:
        sent = []
        plant._diagnostics_publisher.publish = sent.append
        mode = plant.mode
        names = [name for name, _, _ in DIAGNOSTICS] + list(TICK_DIAGNOSTICS)
        layout = JointStateLayout(names, (len(names), 0, 0))
        mode.tick()
        states = [plant.state.copy()]
        for command, load, pause in ((1.5, 200.0, 0.0012), (-0.7, -300.0, 0.0035)):
            mode._command, mode._load = command, load
            time.sleep(pause)
            mode.tick()
            states.append(plant.state.copy())
        ticks = [dict(zip(names, layout.decode(data)[1])) for data in sent]
        assert [tick['tick'] for tick in ticks] == [1.0, 2.0, 3.0]
        assert ticks[0]['tick_duration'] == 0.0 and ticks[0]['tick_substeps'] == 0.0
        for before, after, tick, (command, load, pause) in zip(
                states, states[1:], ticks[1:], ((1.5, 200.0, 0.0012), (-0.7, -300.0, 0.0035))):
            assert (tick['applied_command'], tick['applied_load']) == (command, load)
            assert pause <= tick['tick_duration'] <= 10 * plant.settings.control_period
            assert tick['tick_substeps'] == math.ceil(
                plant.settings.n_substeps * tick['tick_duration'] / plant.settings.control_period
                - 1e-9)
            replayed = before.copy()
            model.advance(replayed, plant.pvec, command, load, tick['tick_duration'],
                          int(tick['tick_substeps']))
            np.testing.assert_array_equal(replayed, after)
    finally:
        plant.destroy_node()
