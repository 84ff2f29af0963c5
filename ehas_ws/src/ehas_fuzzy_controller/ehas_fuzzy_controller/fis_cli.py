"""``fis``: export the controller's FIS as a .fis file, or import one and show its rule table.

Usage::

    fis export OUT.fis [--rule-table literal|odd_symmetric] [--name NAME]
    fis import IN.fis

``import`` reads files written by MATLAB, Octave or fuzzylite (see :mod:`.fis_io`) and prints
the 7x7 table (rows: error term, columns: error-rate term, cells: output term, ``-`` for no
rule) and which built-in table it equals. A file it cannot map onto the controller is one line
``fis: FILE:LINE: problem`` and exit code 2.
"""
import argparse
import sys

import numpy as np

from .errors import FuzzyControllerError
from .fis import NO_RULE, RULE_TABLES, TERMS, builtin_table_name
from .fis_io import DEFAULT_NAME, read_fis, write_fis


def format_table(rules):
    """The rule table as text: a header of error-rate terms, one row per error term."""
    width = max(len(term) for term in TERMS) + 1
    lines = ['E \\ dE'.ljust(width + 1) + ''.join(term.rjust(width) for term in TERMS)]
    for i, term in enumerate(TERMS):
        cells = ('-' if rules[i, j] == NO_RULE else TERMS[rules[i, j]] for j in range(len(TERMS)))
        lines.append(term.ljust(width + 1) + ''.join(cell.rjust(width) for cell in cells))
    return '\n'.join(lines)


def build_parser():
    """Command-line interface of ``fis``."""
    parser = argparse.ArgumentParser(prog='fis', description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest='verb', required=True)
    export = verbs.add_parser('export', help='write the FIS as a MATLAB .fis file')
    export.add_argument('output', help='.fis file to write')
    export.add_argument('--rule-table', choices=sorted(RULE_TABLES), default='literal',
                        help='rule table (default literal, the paper\'s Table 1)')
    export.add_argument('--name', default=DEFAULT_NAME, help=f'FIS name (default {DEFAULT_NAME})')
    load = verbs.add_parser('import', help='read a .fis file and print its rule table')
    load.add_argument('input', help='.fis file (MATLAB, Octave or fuzzylite)')
    return parser


def main(argv=None):
    """Entry point of ``fis``; returns the exit code (2 on a refused file)."""
    args = build_parser().parse_args(argv)
    try:
        if args.verb == 'export':
            write_fis(args.output, RULE_TABLES[args.rule_table], name=args.name)
            print(f'fis: wrote {args.output} ({args.rule_table} rule table)')
            return 0
        model = read_fis(args.input)
    except (FuzzyControllerError, OSError) as error:
        print(f'fis: {error}', file=sys.stderr)
        return 2
    same = builtin_table_name(model.rules)
    print(f"{args.input}: FIS '{model.name}', inputs {model.input_names[0]!r} and "
          f"{model.input_names[1]!r}, output {model.output_name!r}, "
          f'{int(np.sum(model.rules != NO_RULE))} rules; '
          + (f'equals the {same} table' if same else 'not a built-in table'))
    print(format_table(model.rules))
    return 0


if __name__ == '__main__':
    sys.exit(main())
