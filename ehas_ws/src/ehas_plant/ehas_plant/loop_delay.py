"""Loop delay: which command the valve sees in each control period (numba, ROS-free).

The command computed from the sample at ``t_k`` reaches the valve ``loop_delay`` later
(``pvec[model.P_LOOP_DELAY]``, docs/model.md). These kernels turn the delay into whole periods
and delayed substeps and keep the commands still in flight;
:func:`ehas_plant.model.advance_switching` integrates the period. The batch episodes and the lockstep plant node both
call them, so a lockstep episode with a delay equals the batch episode with it bit for bit.
"""
from numba import njit

from ehas_plant.model import P_LOOP_DELAY

_JIT = dict(cache=True, error_model='numpy', nogil=True)


@njit(**_JIT)
def loop_delay_split(pvec, control_period, n_substeps):
    """The loop delay ``pvec[P_LOOP_DELAY]`` as whole periods and delayed substeps.

    The command computed from the sample at ``t_k`` reaches the valve at ``t_k + D``. With
    ``D = q T + m T / n`` (``m`` rounded to the nearest substep, ``0 <= m < n``) the valve
    sees ``u_{k-q-1}`` over the first ``m`` substeps of period k and ``u_{k-q}`` over the rest;
    ``D = 0`` is the ideal loop of the paper (``u_k`` over the whole period).

    Parameters
    ----------
    pvec : ndarray
        Parameter vector.
    control_period : float
        T, s.
    n_substeps : int
        Substeps n per period.

    Returns
    -------
    tuple of int
        ``(q, m)``: whole control periods and delayed substeps of the following period.
    """
    substeps = int(round(pvec[P_LOOP_DELAY] * n_substeps / control_period))
    return substeps // n_substeps, substeps % n_substeps


@njit(**_JIT)
def delay_history_length(whole_periods):
    """Length of the command history :func:`delayed_commands` needs for ``q`` whole periods."""
    return whole_periods + 2


@njit(**_JIT)
def delayed_commands(history, step, command, whole_periods):
    """Store ``u_k`` and return the commands the valve sees in period ``k`` (ring buffer).

    Parameters
    ----------
    history : ndarray
        Zero-initialised buffer of :func:`delay_history_length` entries, kept across the
        periods of one episode (commands before the first one are 0 V).
    step : int
        Control step k >= 0.
    command : float
        ``u_k``, V.
    whole_periods : int
        q of :func:`loop_delay_split`.

    Returns
    -------
    tuple of float
        ``(u_{k-q-1}, u_{k-q})``, V: the first and the second command of
        :func:`ehas_plant.model.advance_switching`.
    """
    length = history.shape[0]
    history[step % length] = command
    # Slots of negative indices have not been written yet in this episode, so they hold 0 V.
    return (history[(step + length - whole_periods - 1) % length],
            history[(step + length - whole_periods) % length])
