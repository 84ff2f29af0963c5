"""Spin loops of the graph nodes: the lockstep fast path (sim) and a deadline loop (realtime).

rclpy's executor costs a few hundred microseconds per message or timer callback (benchmark
``graph_lockstep``), more than the whole lockstep budget of a control period, so the lockstep
subscriptions are drained with ``take_message`` and the executor serves only services,
parameters and timers. rclpy is imported when a loop is called.
"""
import math
import os
import time


def _subscription_handles(polled):
    return [(sub.handle, sub.msg_type, sub.raw, callback) for sub, callback in polled]


def _drain(entries):
    """Take every available message of ``entries`` and pass it to its callback; True if any."""
    took = False
    for handle, msg_type, raw, callback in entries:
        while True:
            taken = handle.take_message(msg_type, raw)
            if taken is None:
                break
            callback(taken[0])
            took = True
    return took


def spin_lockstep(executor, polled, is_hot, lookahead=(), service_interval=0.02,
                  spin_budget=3e-3, idle_timeout=0.1):
    """Spin until interrupted; while lockstep traffic flows, take its messages directly.

    rclpy's executor costs a few hundred microseconds per message (docs/interfaces.md,
    measurements), more than the whole lockstep budget of a control period. While ``is_hot()``
    this loop instead takes every available message of the lockstep subscriptions with
    ``take_message``, polls for up to ``spin_budget`` seconds (yielding the CPU between polls),
    and then blocks in a wait set on just those subscriptions, so a slow peer costs no CPU. A
    process confined to one CPU never polls: it would only take that CPU from the peer it waits
    for. Services, parameters and timers are still served through the executor, every
    ``service_interval`` seconds while hot and continuously while idle.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    polled : list of (subscription, callback)
        Lockstep subscriptions and the callbacks they were created with (the executor may also
        deliver to the same callbacks).
    is_hot : callable
        Returns True while the node expects lockstep messages.
    lookahead : list of (subscription, callback, is_needed)
        Subscriptions whose samples usually arrive ahead of their step (the load profile's
        reference and load): drained on every pass like ``polled``, but waited for only while
        ``is_needed()`` returns True (a step waits for a sample not yet here). Waking up for
        each early sample would cost a context switch and a pass of this loop per sample.
    service_interval : float
        Wall seconds between executor passes while hot (bounds the delay of a parameter change
        or a service call during an episode). One pass costs up to about 1 ms on a loaded
        2-core machine, during which no lockstep message is taken; 20 ms keeps that near 5 %.
    spin_budget : float
        Seconds of polling before blocking. The wait set wakes about 100 us later than a poll
        when the peer runs on another CPU, so 3 ms covers nearly every step of a loaded
        machine; 0 blocks at once (a node off the critical path).
    idle_timeout : float
        Executor wait (s) while not hot; bounds the reaction to a signal.
    """
    # The low-level wait set is what rclpy.wait_for_message uses; the executor's would add the
    # node's services and timers to every wait.
    from rclpy.impl.implementation_singleton import rclpy_implementation
    wait_set = rclpy_implementation.WaitSet(len(polled) + len(lookahead), 0, 0, 0, 0, 0,
                                            executor.context.handle)
    handles = _subscription_handles(polled)
    ahead = [(sub.handle, sub.msg_type, sub.raw, callback, is_needed)
             for sub, callback, is_needed in lookahead]
    everything = handles + [entry[:4] for entry in ahead]
    monotonic = time.monotonic
    sched_yield = os.sched_yield
    next_service = 0.0
    budget = spin_budget
    while executor.context.ok():
        if not is_hot():
            executor.spin_once(timeout_sec=idle_timeout)
            # Checked per episode: a launcher may pin the process after it started.
            budget = 0.0 if len(os.sched_getaffinity(0)) == 1 else spin_budget
            continue
        now = monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = monotonic() + service_interval
        spin_until = now + budget
        while True:
            if _drain(everything):
                if not budget:
                    # Blocking: the wait set returns at once if more arrived meanwhile, which
                    # costs less than another pass of takes that usually find nothing.
                    break
                spin_until = monotonic() + budget
                continue
            now = monotonic()
            if now >= spin_until or now >= next_service or not is_hot():
                break
            # On 2 cores both peers poll; yielding lets the DDS receive threads (and the peer)
            # run instead of waiting for the end of a time slice.
            sched_yield()
        if now < next_service and is_hot():
            wait_set.clear_entities()
            for handle, _, _, _ in handles:
                wait_set.add_subscription(handle)
            for handle, _, _, _, is_needed in ahead:
                if is_needed():
                    wait_set.add_subscription(handle)
            wait_set.wait(int((next_service - now) * 1e9))


def spin_periodic(executor, period, polled, on_tick, service_interval=0.005):
    """Spin until interrupted, calling ``on_tick()`` every ``period`` seconds (realtime mode).

    A deadline loop on the monotonic clock instead of an executor timer: rclpy's executor costs a
    few hundred microseconds per timer or subscription callback, which at 1 kHz would take most
    of a core per node. Before each tick the subscriptions in ``polled`` are drained with
    ``take_message`` (so the tick sees the newest samples); services, parameters and timers are
    served through the executor every ``service_interval`` seconds. Ticks are scheduled at
    ``t_0 + n period``; after an overrun the missed ticks are skipped, not made up in a burst.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor the node was added to.
    period : float
        Tick period (s), > 0.
    polled : list of (subscription, callback)
        Subscriptions to drain before each tick and the callbacks they were created with.
    on_tick : callable
        Called once per period.
    service_interval : float
        Wall seconds between executor passes.
    """
    handles = _subscription_handles(polled)
    next_tick = time.monotonic()
    next_service = next_tick
    while executor.context.ok():
        now = time.monotonic()
        if now >= next_service:
            executor.spin_once(timeout_sec=0.0)
            next_service = now + service_interval
            now = time.monotonic()
        if now < next_tick:
            time.sleep(min(next_tick, next_service) - now)
            continue
        _drain(handles)
        on_tick()
        next_tick += period
        if next_tick < now:
            next_tick += period * math.ceil((now - next_tick) / period)

