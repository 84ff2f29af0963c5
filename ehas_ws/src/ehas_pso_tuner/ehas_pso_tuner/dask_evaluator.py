"""The batch evaluator's episodes on a Dask cluster (``evaluator: dask``).

The rows of an iteration (particles x variants, see :class:`~ehas_pso_tuner.fitness.BatchEvaluator`)
are cut into chunks of ``chunk_rows`` consecutive rows; each chunk is one Dask task that runs one
``run_episode_batch`` call on a worker. Rows are independent and each is computed by the same
kernel on the same inputs, so the fitness equals the batch evaluator's bit for bit, whatever the
chunking and whichever worker runs a chunk.

What a task carries is small: the recipe of the evaluator (``make_batch_evaluator`` with the
settings and the base plant, a few kB), the SHA-256 digest of the variants it must produce, and
the chunk's variant numbers, gains and pruning bounds. A worker builds the evaluator from the
recipe once, keeps it for the next chunks, and refuses to run if its variants differ from the
client's (another package version or scenario file on that host). A worker that dies
mid-iteration loses nothing: the scheduler runs its chunks again on another worker.

Without a scheduler address a ``LocalCluster`` is started with one single-threaded worker
process per core (numba limited to one thread per task, so the cores are not
oversubscribed); with ``scheduler_address`` the client connects to a running scheduler, and an
unreachable one is a :class:`~ehas_pso_tuner.errors.TunerError` naming the address.
"""
import math
import os

import numba
import numpy as np
from distributed import Client, KilledWorker, LocalCluster

from ehas_pso_tuner.errors import TunerError, check_integer, check_real

#: With ``chunk_rows`` 0 the rows of an iteration are cut into about this many chunks per worker
#: thread: enough for load balance when episodes abort early or workers differ in speed.
CHUNKS_PER_THREAD = 4

#: The evaluators a worker process has built, by variant digest (one per run in practice).
_WORKER_EVALUATORS = {}


def _chunk_result(build, digest, numba_threads, variant_index, gains, cost_bound):
    """Task body on a worker: ``run_rows`` of the evaluator that ``build()`` makes."""
    if numba_threads:
        # Per task: numba's thread count is a setting of the calling thread.
        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))
    evaluator = _WORKER_EVALUATORS.get(digest)
    if evaluator is None:
        evaluator = build()
        found = evaluator.variants.digest()
        if found != digest:
            raise TunerError(f'this worker (pid {os.getpid()}) builds other variants than the '
                             f'client (digest {found[:12]} instead of {digest[:12]}): run the '
                             'workers with the same package versions and scenario files as the '
                             'client (docs/scale-out.md)')
        _WORKER_EVALUATORS.clear()
        _WORKER_EVALUATORS[digest] = evaluator
    return evaluator.run_rows(variant_index, gains, cost_bound)


def connect(scheduler_address='', timeout=10.0, n_workers=None):
    """A Dask client: on a running scheduler, or on a new LocalCluster of this machine.

    Parameters
    ----------
    scheduler_address : str
        ``tcp://host:port`` of a running ``dask scheduler``; ``''`` starts a LocalCluster.
    timeout : float
        Seconds to wait for the scheduler (s).
    n_workers : int, optional
        LocalCluster workers (single-threaded processes); default one per core.

    Returns
    -------
    client : distributed.Client
    cluster : distributed.LocalCluster or None
        The cluster started here (the caller closes it), None for an existing scheduler.

    Raises
    ------
    TunerError
        If the scheduler cannot be reached within ``timeout`` (the message names the address).
    """
    timeout = check_real('scheduler_timeout', timeout, 0.0, min_inclusive=False, unit='s')
    if scheduler_address:
        try:
            return Client(scheduler_address, timeout=timeout), None
        except (OSError, TimeoutError, ValueError) as error:
            raise TunerError(f'scheduler_address={scheduler_address!r} cannot be reached within '
                             f'{timeout:g} s ({type(error).__name__}: {error}): start `dask '
                             'scheduler` there and check host, port and firewall, or set '
                             "scheduler_address '' for a local cluster") from None
    if n_workers is None:
        n_workers = os.cpu_count() or 1
    n_workers = check_integer('n_workers', n_workers, 1)
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    try:
        return Client(cluster, timeout=timeout), cluster
    except BaseException:
        cluster.close()
        raise


class DaskEvaluator:
    """Evaluate particles like :class:`~ehas_pso_tuner.fitness.BatchEvaluator`, on Dask workers.

    Parameters
    ----------
    build : callable
        Picklable, no arguments, returns the BatchEvaluator to reproduce, e.g.
        ``functools.partial(tuning.make_batch_evaluator, settings)``. Called here once and on
        every worker once.
    scheduler_address : str
        See :func:`connect`; ignored with ``client``.
    timeout : float
        See :func:`connect` (s).
    chunk_rows : int
        Rows (episodes) per task; 0 (default) cuts every iteration into about
        :data:`CHUNKS_PER_THREAD` chunks per worker thread.
    client : distributed.Client, optional
        Use this client (not closed by :meth:`close`) instead of connecting.
    numba_threads : int, optional
        numba threads per task; 0 leaves the workers' setting (``NUMBA_NUM_THREADS``). Default
        1 on a LocalCluster started here (one worker per core), else 0.

    Attributes
    ----------
    client : distributed.Client
    last_itae, last_status, last_total_variation, last_steps : numpy.ndarray or None
        As for the batch evaluator, shape (n_particles, n_variants).
    last_periods : dict or None
        As for the batch evaluator: ``periods_run`` and ``periods_saved`` of the last call.
    """

    #: Exact pruning, as the batch evaluator it reproduces.
    prunes = True

    def __init__(self, build, scheduler_address='', timeout=10.0, chunk_rows=0, client=None,
                 numba_threads=None):
        self._build = build
        self._local = build()
        self._digest = self._local.variants.digest()
        self._chunk_rows = check_integer('chunk_rows', chunk_rows, 0)
        self._cluster = None
        self._owns_client = client is None
        if client is None:
            client, self._cluster = connect(scheduler_address, timeout)
        self.client = client
        if numba_threads is None:
            numba_threads = 1 if self._cluster is not None else 0
        self._numba_threads = check_integer('numba_threads', numba_threads, 0)

    @property
    def variants(self):
        """The :class:`~ehas_pso_tuner.uncertainty.VariantTable` in use."""
        return self._local.variants

    @property
    def fitness_settings(self):
        """The :class:`~ehas_pso_tuner.fitness.FitnessSettings` in use."""
        return self._local.fitness_settings

    @property
    def episodes_per_particle(self):
        """Episodes run per particle (the number of variants)."""
        return self._local.episodes_per_particle

    @property
    def last_itae(self):
        """ITAE per episode of the last call (m s^2), shape (n_particles, n_variants)."""
        return self._local.last_itae

    @property
    def last_status(self):
        """Status per episode of the last call, shape (n_particles, n_variants)."""
        return self._local.last_status

    @property
    def last_total_variation(self):
        """Command total variation per episode of the last call (V)."""
        return self._local.last_total_variation

    @property
    def last_steps(self):
        """Control periods run per episode of the last call."""
        return self._local.last_steps

    @property
    def last_periods(self):
        """``periods_run`` and ``periods_saved`` of the last call (dict or None)."""
        return self._local.last_periods

    def chunk_size(self, n_rows):
        """Rows per task for an iteration of ``n_rows`` rows (int)."""
        if self._chunk_rows:
            return self._chunk_rows
        threads = max(1, sum(self.client.nthreads().values()))
        return max(1, math.ceil(n_rows / (CHUNKS_PER_THREAD * threads)))

    def evaluate(self, particles, bounds=None):
        """Fitness of each particle, equal bit for bit to the batch evaluator's.

        Parameters
        ----------
        particles : array_like, shape (n_particles, 3)
            Columns ``[KI, KP, KU]``.
        bounds : array_like, shape (n_particles,), optional
            Pruning bounds, as for :meth:`~ehas_pso_tuner.fitness.BatchEvaluator.evaluate`.

        Returns
        -------
        numpy.ndarray, shape (n_particles,)
        """
        variant_index, gains = self._local.rows(particles)
        n_particles = len(gains) // self.episodes_per_particle
        cost_bound = (None if bounds is None
                      else self._local.row_cost_bounds(bounds, n_particles))
        size = self.chunk_size(len(gains))
        futures = [self.client.submit(
            _chunk_result, self._build, self._digest, self._numba_threads,
            variant_index[start:start + size], gains[start:start + size],
            None if cost_bound is None else cost_bound[start:start + size], pure=False)
            for start in range(0, len(gains), size)]
        try:
            parts = self.client.gather(futures)
        except KilledWorker as error:
            raise TunerError(f'a chunk of episodes was lost with every worker that ran it '
                             f'({error}): check the workers\' memory and logs; the checkpoint '
                             'holds every completed iteration') from None
        finally:
            # After Ctrl-C or a failed chunk nothing of this iteration is worth finishing.
            self.client.cancel(futures)
        return self._local.combine(n_particles, *(np.concatenate(column)
                                                  for column in zip(*parts)))

    def close(self):
        """Close the client and stop the LocalCluster if this evaluator started them."""
        if self._owns_client:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
