"""Draw the FIS control surface dU(E, dE) to a PNG file (``draw_surface`` console script)."""
import argparse
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen before pyplot loads)

from .errors import FuzzyControllerError  # noqa: E402
from .fis import RULE_TABLES, control_surface  # noqa: E402


def draw_surface(path, rule_table='literal', points_per_axis=101):
    """Draw the control surface and its contour map to a PNG file.

    Parameters
    ----------
    path : str or os.PathLike
        Output PNG file.
    rule_table : str
        ``'literal'`` (Table 1 as printed) or ``'odd_symmetric'``.
    points_per_axis : int
        Grid points per input axis on [-1, 1].
    """
    if rule_table not in RULE_TABLES:
        raise FuzzyControllerError(
            f'rule_table: value {rule_table!r} is not allowed; expected one of {sorted(RULE_TABLES)}')
    error_input, error_rate_input, output = control_surface(RULE_TABLES[rule_table],
                                                            points_per_axis)
    figure = plt.figure(figsize=(11.0, 4.8))
    surface_axes = figure.add_subplot(1, 2, 1, projection='3d')
    surface_axes.plot_surface(error_input, error_rate_input, output, cmap='coolwarm',
                              linewidth=0, antialiased=True)
    surface_axes.set_xlabel('E')
    surface_axes.set_ylabel('dE')
    surface_axes.set_zlabel('dU')
    surface_axes.set_title(f'control surface ({rule_table} Table 1)')
    contour_axes = figure.add_subplot(1, 2, 2)
    filled = contour_axes.contourf(error_input, error_rate_input, output, levels=21, cmap='coolwarm')
    contour_axes.contour(error_input, error_rate_input, output, levels=[0.0], colors='k',
                         linewidths=0.8)
    contour_axes.set_xlabel('E')
    contour_axes.set_ylabel('dE')
    contour_axes.set_aspect('equal')
    contour_axes.set_title('dU contours (black: dU = 0)')
    figure.colorbar(filled, ax=contour_axes, label='dU')
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv=None):
    """Command line: ``draw_surface --out surface.png --rules literal|odd_symmetric``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default='control_surface.png', help='PNG file to write')
    parser.add_argument('--rules', choices=sorted(RULE_TABLES), default='literal',
                        help='rule table (default: literal Table 1)')
    parser.add_argument('--points', type=int, default=101,
                        help='grid points per input axis (default: 101)')
    args = parser.parse_args(argv)
    if args.points < 2:
        parser.error(f'--points {args.points} is not allowed; expected >= 2')
    draw_surface(args.out, args.rules, args.points)
    print(args.out)
    return 0


if __name__ == '__main__':
    sys.exit(main())
