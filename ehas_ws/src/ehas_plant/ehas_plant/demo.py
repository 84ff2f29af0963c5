"""Plant-only demo: open-loop valve step at X0 = 8e-5 m and 235e-5 m, printed and plotted."""
import argparse
import os
import sys

import numpy as np

from ehas_plant import model
from ehas_plant.errors import PlantError
from ehas_plant.parameters import PlantParameters
from ehas_plant.plant import Plant

LEAKAGE_OPENINGS = (8e-5, 235e-5)


def step_response(params, command_voltage, step_time, duration, load_force, start_position):
    """Open-loop response to a valve command step.

    Parameters
    ----------
    params : PlantParameters
        Plant parameters.
    command_voltage : float
        Command after ``step_time``, V (0 V before).
    step_time, duration : float
        Step instant and run length, s.
    load_force : float
        Constant load, N (positive opposes extension).
    start_position : float
        Initial piston position, m.

    Returns
    -------
    dict of str to ndarray
        ``time`` (s) and one array per state name and output name (SI).
    """
    plant = Plant(params)
    plant.reset(start_position)
    steps = int(round(duration / plant.control_period))
    names = model.STATE_NAMES + model.OUTPUT_NAMES
    series = {name: np.empty(steps + 1) for name in ('time',) + names}

    def record(k, command):
        values = list(plant.state) + list(plant.outputs(command, load_force).values())
        series['time'][k] = plant.time
        for name, value in zip(names, values):
            series[name][k] = value

    record(0, 0.0)
    for k in range(steps):
        command = command_voltage if plant.time >= step_time else 0.0
        plant.step(command, load_force)
        record(k + 1, command)
    return series


def _plot(results, command_voltage, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 9))
    for x0, series in results.items():
        label = f'X0 = {x0:g} m'
        t = series['time']
        axes[0].plot(t, series['position'] * 1e3, label=label)
        axes[1].plot(t, series['velocity'] * 1e3, label=label)
        axes[2].plot(t, series['chamber1_pressure'] * 1e-6, label=f'P1, {label}')
        axes[2].plot(t, series['chamber2_pressure'] * 1e-6, '--', label=f'P2, {label}')
        axes[3].plot(t, series['internal_leakage_flow'] * 6e4, label=label)
    axes[0].set_ylabel('position (mm)')
    axes[1].set_ylabel('velocity (mm/s)')
    axes[2].set_ylabel('pressure (MPa)')
    axes[3].set_ylabel('supply flow Q_S (L/min)')
    axes[3].set_xlabel('time (s)')
    axes[0].set_title(f'Open-loop valve step to {command_voltage:g} V')
    for axis in axes:
        axis.grid(True)
        axis.legend(fontsize='small')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def main(argv=None):
    """Run the demo; prints a table and writes ``step_response.png`` into ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--out', default='out/demo', help='output directory (created)')
    parser.add_argument('--command', type=float, default=5.0, help='step command, V')
    parser.add_argument('--step-time', type=float, default=0.1, help='step instant, s')
    parser.add_argument('--duration', type=float, default=1.5, help='run length, s')
    parser.add_argument('--load', type=float, default=250.0,
                        help='constant load, N (positive opposes extension)')
    parser.add_argument('--start', type=float, default=0.1, help='initial position, m')
    args = parser.parse_args(argv)
    if not 0.0 <= args.step_time < args.duration:
        parser.error(f'--step-time {args.step_time} must be in [0, --duration {args.duration})')
    try:
        results = {x0: step_response(PlantParameters(leakage_opening=x0), args.command,
                                     args.step_time, args.duration, args.load, args.start)
                   for x0 in LEAKAGE_OPENINGS}
    except PlantError as error:
        parser.error(str(error))
    print(f'Open-loop valve step 0 -> {args.command:g} V at t = {args.step_time:g} s, '
          f'load {args.load:g} N, start {args.start:g} m')
    print(f'{"X0 (m)":>9} {"t (s)":>6} {"x (mm)":>9} {"v (mm/s)":>9} {"P1 (MPa)":>9} '
          f'{"P2 (MPa)":>9} {"Q_S (L/min)":>11}')
    for x0, series in results.items():
        for t_show in np.linspace(0.0, args.duration, 6):
            k = int(np.argmin(np.abs(series['time'] - t_show)))
            print(f'{x0:9.2e} {series["time"][k]:6.3f} {series["position"][k] * 1e3:9.3f} '
                  f'{series["velocity"][k] * 1e3:9.3f} '
                  f'{series["chamber1_pressure"][k] * 1e-6:9.4f} '
                  f'{series["chamber2_pressure"][k] * 1e-6:9.4f} '
                  f'{series["internal_leakage_flow"][k] * 6e4:11.4f}')
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, 'step_response.png')
    _plot(results, args.command, path)
    print(f'plot: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
