"""Abort limits of a graph episode, the same as the ROS-free episode's (SI units)."""
import dataclasses
import math

from ehas_pso_tuner.episode import DEFAULT_ERROR_LIMIT
from ehas_pso_tuner.errors import TunerError, check_real


@dataclasses.dataclass(frozen=True)
class EpisodeLimits:
    """Abort limits of a graph episode, the same as ``episode.run_episode``'s (SI).

    Attributes
    ----------
    error_limit : float
        Abort when ``|r_k - y_k|`` exceeds it (m), > 0.
    min_position, max_position : float
        Abort when the measured position leaves ``[min_position, max_position]`` (m).
    """

    error_limit: float = DEFAULT_ERROR_LIMIT
    min_position: float = 0.0
    max_position: float = math.inf

    def __post_init__(self):
        check_real('error_limit', self.error_limit, 0.0, min_inclusive=False, unit='m')
        check_real('min_position', self.min_position, unit='m')
        if not (isinstance(self.max_position, (int, float)) and not isinstance(
                self.max_position, bool) and self.max_position > self.min_position):
            raise TunerError(f'max_position={self.max_position!r} is not allowed: use a number '
                             f'greater than min_position={self.min_position!r} m (inf: none)')

    def violation(self, reference, position):
        """Return why ``(reference, position)`` (m) breaks a limit, or ``''``."""
        if not (self.min_position <= position <= self.max_position):
            return (f'stroke_limit: position {position!r} m outside [{self.min_position}, '
                    f'{self.max_position}] m')
        if abs(reference - position) > self.error_limit:
            return (f'error_limit: tracking error {reference - position!r} m beyond '
                    f'{self.error_limit} m')
        return ''
