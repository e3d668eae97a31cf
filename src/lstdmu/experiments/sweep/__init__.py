"""Sweeps of many seeded runs: resumable, parallel, bit-for-bit reproducible.

An experiment is a list of :class:`Task` s, one per run. :func:`run_sweep` runs every
task that is not already done and returns the long-form result rows of all of them::

    tasks = [Task(f"fig1/lstd/x={x}/run={r:03d}", "mypackage.fig1:run",
                  {"x": x, "run": r}, seed=1000 * x + r) for x in xs for r in range(100)]
    rows = run_sweep(tasks, "results/fig1", jobs=-1)
    write_table(rows, "results/fig1/table.csv", "results/fig1/table.parquet")

Contract of a task function
    ``fn`` names a module-level function as ``"package.module:function"``; it must be
    importable in the worker processes (so not ``__main__`` or a test folder that is
    not on the workers' ``sys.path``). It is called as ``fn(params, seed)`` and returns
    a list of flat row dicts (values ``str``, ``int``, ``float``, ``bool`` or ``None``;
    NumPy scalars are converted with ``.item()``). The rows are used as returned:
    ``run_sweep`` adds no column. ``params`` is handed to the function as a fresh copy
    decoded from its JSON text (tuples arrive as lists), the very value recorded on
    disk, so a run depends on nothing but what its run file records. Floats are written
    with ``repr`` and so round-trip exactly; ``nan`` and ``inf`` are written as Python's
    ``json`` writes them (``NaN``, ``Infinity``).

Layout of the output folder
    Each finished run is ``out_dir/runs/<key>.json``; the ``/`` of a key become
    sub-folders (``"fig1/lstd/x=10/run=003"`` -> ``runs/fig1/lstd/x=10/run=003.json``).
    A key is one or more ``/``-separated segments of ``A-Z a-z 0-9 . _ = + , @ -``;
    a segment does not start or end with ``.`` (at most 200 characters). The file holds
    ``{"key", "fn", "params", "seed", "config_hash", "rows", "nonfinite", "elapsed_s",
    "finished_at", "digest"}``: ``config_hash`` is the SHA-256 of the canonical JSON of
    ``{"fn", "params"}``, ``nonfinite`` lists the ``[row, column]`` cells whose float is
    NaN or infinite, ``finished_at`` is UTC ISO 8601 and ``digest`` is the SHA-256 of the
    canonical JSON of all the other fields. It is written to ``.<name>.<random>.tmp`` in
    the same folder, fsynced and renamed with :func:`os.replace`, so a kill at any moment
    leaves either no run file or a complete one; a leftover ``.*.tmp`` never counts as
    done and may be deleted. While a sweep runs, ``out_dir/.lstdmu.lock`` holds the
    folder (:func:`folder_lock`): a second sweep on the same folder is refused.

Resuming and integrity
    A rerun with the same tasks and folder loads the finished runs instead of running
    them, after verifying each file: a regular file, valid JSON with every field, the
    digest of its content, its task identity (key, ``config_hash`` of its own fn and
    params, seed), rows that are dicts of ``str``, ``int``, ``float``, ``bool`` or
    ``None`` with the required ``columns``, and floats finite except the cells listed in
    ``nonfinite``. A file that fails (a changed value, a flipped digit, ``rows: []``, a
    directory in place of the file, a file of an older lstdmu without a digest, ...) is
    never used: it is renamed to ``<name>.json.corrupt`` (kept for inspection), the run
    is recomputed, and ``notify`` (default: a :class:`SweepWarning`) gets one message
    per file naming it and the reason. A verified run file whose ``fn``, ``params``
    (compared as canonical JSON, so ``10`` and ``10.0`` differ) or ``seed`` differ from
    the task's is the result of another config: :class:`~lstdmu.errors.DataError` is
    raised before anything runs, naming the key and the differing fields. Use another
    folder (or delete this one) to recompute.

Backends
    ``jobs == 1`` and no ``scheduler``: in this process, in task order. ``jobs > 1`` (or
    negative, joblib's convention: ``-1`` = all cores): joblib's ``loky`` processes.
    ``scheduler`` (an address such as ``"tcp://host:8786"``, or a
    ``distributed.Client``): tasks are submitted to that Dask cluster and ``jobs`` is
    ignored; an address that does not answer within ``connect_timeout`` seconds is a
    :class:`~lstdmu.errors.DataError` naming it. In every case the run files are written
    by this process as the results arrive, and the returned rows are in task order,
    identical whatever the backend.

BLAS threads
    Runs are parallel across processes, so each run should use one BLAS thread (also
    the condition for bit-for-bit equal results across backends, as a multi-threaded
    BLAS may sum in another order). ``blas_threads=1`` (the default) sets
    ``OMP/OPENBLAS/MKL/BLIS/VECLIB/NUMEXPR_NUM_THREADS`` in joblib's workers before they
    import NumPy (joblib's ``inner_max_num_threads``); Dask's nannies set
    ``OMP/MKL/OPENBLAS_NUM_THREADS=1`` in their workers by default
    (``distributed.nanny.pre-spawn-environ``). When ``threadpoolctl`` is installed,
    every run (serial ones too) is also wrapped in ``threadpool_limits(blas_threads)``.
    Without it, a serial sweep uses the BLAS threads of the calling process: set
    ``OMP_NUM_THREADS=1`` before starting Python to compare serial results bit for bit
    with parallel ones on a machine whose BLAS is not deterministic across threads.

Failures
    An exception in a task stops the sweep (pending tasks are cancelled) and is raised
    again as :class:`TaskError`, whose message names the task key; the original
    exception is its ``__cause__`` and the worker's traceback is added as a note.
    Finished runs stay on disk, so the next call resumes. An interrupt (Ctrl-C, or
    SIGTERM turned into :class:`KeyboardInterrupt` by the caller) stops the pending tasks
    and shuts joblib's worker processes down before it propagates. A killed calling
    process (SIGKILL) cannot do that: joblib's workers notice that their parent is gone
    and exit within a second. A Dask worker lost while running tasks (killed, out of
    memory) stops the sweep with :class:`~lstdmu.td.distributed.WorkerLostError`.

Warnings
    A warning raised by a task in a worker process (joblib or Dask) is sent back with
    the result and raised again in this process, so it shows as the caller shows its
    own (once per distinct message), not in the worker's raw format.
"""

from ..._lock import LOCK_NAME, SweepWarning, folder_lock
from .driver import run_sweep
from .store import run_path
from .tables import TABLE_COLUMNS, read_table, write_table
from .tasks import Task, TaskError, config_hash, validate_tasks

__all__ = [
    "LOCK_NAME",
    "TABLE_COLUMNS",
    "SweepWarning",
    "Task",
    "TaskError",
    "config_hash",
    "folder_lock",
    "read_table",
    "run_path",
    "run_sweep",
    "validate_tasks",
    "write_table",
]
