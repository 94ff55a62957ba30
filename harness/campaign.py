"""Where a campaign's trials run: in this process, in local worker processes, or on a Dask cluster.

A campaign is a list of :class:`Trial` (a configuration, its seed, the strategy);
:func:`records` runs them and yields each trial's record as it finishes (in the order they
finish, not the order given). A trial is reproducible from its configuration and seed alone
(:func:`harness.runner.run_trial`), so where it ran changes nothing in its record:

* ``workers=1``: one after the other in this process (``on_step`` sees every step);
* ``workers=N``: N local worker processes (:class:`multiprocessing.pool.Pool`, one trial at a
  time each). The workers ignore SIGINT: a Ctrl-C reaches this process, which stops them;
* ``client``: the workers of an existing Dask distributed cluster (:func:`connect`; ``dask`` is
  imported only then, from the optional ``campaign`` extra). The cluster's workers need this
  package installed, the same version, to import :func:`run`.

Stopping the iteration (an exception, Ctrl-C) stops the local workers at once and cancels
what the cluster has not finished; finished records are the caller's to keep
(:mod:`harness.results`).
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any

from companion.config import MissionConfig
from companion.strategies import Searcher
from harness.runner import run_trial
from sim_vehicle.world import World

__all__ = ["Trial", "run", "records", "connect", "CONNECT_TIMEOUT"]

#: s to wait for a Dask scheduler to answer
CONNECT_TIMEOUT = 10.0


@dataclass(frozen=True)
class Trial:
    """One trial of a campaign: the configuration's name (its sweep assignment) and mission
    config, the world, the seed and the strategy."""

    config: dict[str, Any]
    cfg: MissionConfig
    world: World
    seed: int
    strategy: str


def run(trial: Trial, on_step: Callable[[int, Searcher], None] | None = None) -> dict[str, Any]:
    """Run one trial in this process; its record: ``{"config": ..., **TrialResult.to_json()}``."""
    result = run_trial(trial.cfg, trial.world, seed=trial.seed, strategy=trial.strategy,
                       on_step=on_step)
    return {"config": trial.config, **result.to_json()}


def _worker_signals() -> None:
    """A local worker leaves Ctrl-C to the campaign's process and dies of SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def connect(scheduler: str) -> Any:
    """A ``distributed.Client`` of the Dask scheduler at ``scheduler`` (``tcp://HOST:8786``).

    Raises ``ValueError`` (one line) when dask is not installed or the scheduler does not answer
    within :data:`CONNECT_TIMEOUT`.
    """
    try:
        from distributed import Client
    except ImportError:
        raise ValueError("--scheduler needs Dask: pip install 'auv-perception-search[campaign]' "
                         "(dask[distributed])") from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"--scheduler {scheduler}: cannot connect: {exc}") from None


def records(trials: Sequence[Trial], workers: int = 1, client: Any = None,
            on_step: Callable[[int, Searcher], None] | None = None) -> Generator[dict[str, Any], None, None]:
    """Each trial's record (:func:`run`) as it finishes: on ``client``'s cluster when given, else
    in ``min(workers, len(trials))`` local processes, in this one when that is 1 (see the module
    docstring)."""
    if client is not None:
        from distributed import as_completed

        futures = client.map(run, trials, pure=False)
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            client.cancel(futures)
        return
    n = min(workers, len(trials))
    if n <= 1:
        for t in trials:
            yield run(t, on_step)
        return
    with multiprocessing.Pool(n, initializer=_worker_signals) as pool:  # leaving it terminates
        yield from pool.imap_unordered(run, trials)
