"""Progress on the terminal: of a tuning run (its callback's data and bar) and of graph episodes."""
import dataclasses
import math
import sys
import time

from ehas_pso_tuner.errors import check_integer


@dataclasses.dataclass(frozen=True)
class ProgressInfo:
    """What a progress callback receives after each iteration.

    Attributes
    ----------
    iteration : int
        Completed iterations (1..total).
    total : int
        Iterations of the run.
    best_fitness : float
        Best fitness so far (m s^2 for ITAE), ``inf`` before any finite one.
    best_gains : tuple of float or None
        ``(KI, KP, KU)`` of the best so far.
    iteration_best_fitness : float
        Best fitness of this iteration's swarm.
    n_infinite : int
        Particles of this iteration with ``+inf`` (aborted episodes).
    elapsed_s : float
        Wall time of the run so far (s), resumed sessions included.
    eta_s : float
        Estimated remaining wall time (s), from this session's mean time per iteration.
    episodes_per_s : float
        Episodes evaluated per second of wall time in this session (particles times the
        evaluator's ``episodes_per_particle``, 1 for an evaluator without it).
    periods_saved : int
        Control periods this iteration's pruned episodes did not run (0 without pruning).
    pruning_saved_fraction : float
        ``periods_saved`` over the periods this iteration would have run without pruning
        (0 to 1).
    """

    iteration: int
    total: int
    best_fitness: float
    best_gains: tuple
    iteration_best_fitness: float
    n_infinite: int
    elapsed_s: float
    eta_s: float
    episodes_per_s: float
    periods_saved: int = 0
    pruning_saved_fraction: float = 0.0


def _format_duration(seconds):
    if not math.isfinite(seconds):
        return '--:--'
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, seconds = divmod(rest, 60)
    return f'{hours}:{minutes:02d}:{seconds:02d}' if hours else f'{minutes:02d}:{seconds:02d}'


class ProgressBar:
    """Terminal progress callback for :func:`run_tuning` (no third-party dependency).

    On a terminal the bar redraws in place; otherwise (a log file, CI) one line is printed per
    tenth of the run, so a log stays short.

    Parameters
    ----------
    stream : file-like, optional
        Default ``sys.stderr``.
    width : int
        Characters of the bar itself.
    """

    def __init__(self, stream=None, width=30):
        self._stream = sys.stderr if stream is None else stream
        self._width = check_integer('width', width, 1, 200)
        self._interactive = bool(getattr(self._stream, 'isatty', lambda: False)())
        self._last_tenth = -1

    def format(self, info):
        """The progress line for ``info`` (str, without line ending)."""
        filled = int(self._width * info.iteration / info.total)
        bar = '#' * filled + '-' * (self._width - filled)
        gains = ('' if info.best_gains is None else
                 ' KI={:.4g} KP={:.4g} KU={:.4g}'.format(*info.best_gains))
        failed = f' inf={info.n_infinite}' if info.n_infinite else ''
        pruned = (f' pruned {100.0 * info.pruning_saved_fraction:.0f} %' if info.periods_saved
                  else '')
        return (f'[{bar}] {info.iteration}/{info.total} best {info.best_fitness:.6g}{gains}'
                f'{failed}{pruned} {info.episodes_per_s:.4g} episodes/s elapsed '
                f'{_format_duration(info.elapsed_s)} ETA {_format_duration(info.eta_s)}')

    def __call__(self, info):
        line = self.format(info)
        last = info.iteration >= info.total
        if self._interactive:
            self._stream.write('\r' + line + ('\n' if last else ''))
        else:
            tenth = (10 * info.iteration) // info.total
            if tenth == self._last_tenth and not last:
                return
            self._last_tenth = tenth
            self._stream.write(line + '\n')
        self._stream.flush()


class EpisodeProgress:
    """Live progress line of running graph episodes, for ``run_episodes(progress=...)``.

    Called at every poll of the episodes (every few milliseconds), it writes a line at most
    every ``interval`` seconds: the share of control periods recorded, the elapsed wall time and
    the ETA at the rate so far. On a terminal the line redraws in place.

    Parameters
    ----------
    label : str
        Start of the line (e.g. ``'demo: FLC graph episode'``).
    stream : file-like, optional
        Default ``sys.stderr``.
    interval : float
        Least wall time between two lines, s.
    clock : callable
        Monotonic clock in seconds (a parameter for the tests).
    """

    def __init__(self, label, stream=None, interval=5.0, clock=time.monotonic):
        self._label = label
        self._stream = sys.stderr if stream is None else stream
        self._interval = float(interval)
        self._clock = clock
        self._interactive = bool(getattr(self._stream, 'isatty', lambda: False)())
        self._started = None
        self._last = -math.inf
        self._open_line = False

    def format(self, done, total, elapsed):
        """The progress line after ``elapsed`` s with ``done`` of ``total`` control periods."""
        fraction = done / total if total else 0.0
        eta = elapsed * (1.0 - fraction) / fraction if fraction > 0.0 else math.inf
        return (f'{self._label}: {100.0 * fraction:3.0f} % ({done}/{total} control periods) '
                f'elapsed {_format_duration(elapsed)} ETA {_format_duration(eta)}')

    def __call__(self, done, total):
        now = self._clock()
        if self._started is None:
            self._started = now
        if now - self._last < self._interval:
            return
        self._last = now
        line = self.format(done, total, now - self._started)
        self._stream.write('\r' + line if self._interactive else line + '\n')
        self._open_line = self._interactive
        self._stream.flush()

    def finish(self):
        """End a line left open on a terminal (call once the episodes are over)."""
        if self._open_line:
            self._stream.write('\n')
            self._stream.flush()
            self._open_line = False
