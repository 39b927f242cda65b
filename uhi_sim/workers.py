"""Distributed runs: one run's configurations split between worker processes (Dask distributed).

The paper names distributed runs as a next step; this is the configuration-level form of it. A run's
configurations are independent once the sun path and the view box are fixed (both come from the
whole config, whichever configurations a process renders), so each worker process renders a *shard*
of them and every result is the one a single process would write.

- **Shards** (:func:`shards`): configurations that share a render (identical tree geometry, or the
  same opaque parts under ``effects: transmission``) stay in one shard, so nothing is rendered twice
  except the DSM-only geometry, which any shard that needs it renders for itself. Shards are
  balanced by their render work (renders x faces), largest first onto the least-loaded worker.
- **Workers** read and check the inputs themselves (:func:`~uhi_sim.prepare.prepare`: the same files,
  so they must be on a file system every worker sees, at the same paths), refuse to go on if any
  input hash differs from the one the coordinator computed, make their own GL context
  (:mod:`uhi_sim.render.context`; ``gl_devices`` or ``UHI_SIM_GL_DEVICE`` picks the EGL device), and
  write each configuration's NetCDF atomically into the run's folder as soon as it is done.
- **The coordinator** (the ``uhi-sim run`` process) holds the folder's lock, shows one progress bar
  over every worker's renders, waits for every shard (a failing shard does not stop the others:
  their results are kept), and ranks and draws the maps only when every shard is done.

``Workers(n=4)`` starts a local cluster of 4 single-threaded processes (``uhi-sim run --workers 4``);
``Workers(scheduler="tcp://host:8786")`` uses a running Dask cluster (``--scheduler``), one shard
per worker. Time-major runs with ``render.share_static`` share the DSM's render between the
configurations of a shard, not between shards.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
import time
import warnings
from dataclasses import dataclass

from tqdm import tqdm

from uhi_sim import __version__
from uhi_sim.compute import Computed, compute
from uhi_sim.config import RunConfig
from uhi_sim.errors import ConfigError, UhiSimError, UhiSimWarning
from uhi_sim.passes import PassCounts
from uhi_sim.plan import TERRAIN, Plan, make_plan, plan_views, run_warnings
from uhi_sim.prepare import Scene, prepare
from uhi_sim.tiles import compute_tile

#: the prefix of the Dask event topic a run's render counts travel on (one topic per run)
TOPIC = "uhi-sim-progress"

# One GL shard at a time per process: a worker started with several threads runs its shards in turn.
_GL_LOCK = threading.Lock()


class WorkerError(UhiSimError, RuntimeError):
    """A worker process failed or died; the configurations other workers finished are kept."""


@dataclass(frozen=True)
class Workers:
    """Where a run renders, when not in its own process.

    Attributes
    ----------
    n : int, optional
        Local worker processes (a ``distributed.LocalCluster``, one thread each).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); one shard per worker it has.
    gl_devices : tuple of int
        EGL device indices for the local workers, assigned in turn (worker ``i`` gets
        ``gl_devices[i % len]``); empty: each worker's ``UHI_SIM_GL_DEVICE`` (default device 0).
    """

    n: int | None = None
    scheduler: str | None = None
    gl_devices: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.gl_devices and self.n is None:
            raise ConfigError("--gl-devices: only with --workers N (a cluster's workers set UHI_SIM_GL_DEVICE "
                              "themselves)")
        if (self.n is None) == (self.scheduler is None):
            raise ConfigError("--workers N and --scheduler ADDRESS: give one of them, not both")
        if self.n is not None and self.n < 1:
            raise ConfigError(f"--workers: {self.n} is not a number of processes (1 or more)")
        if any(d < 0 for d in self.gl_devices):
            raise ConfigError(f"--gl-devices: {list(self.gl_devices)} holds a negative EGL device index")

    @property
    def local(self) -> bool:
        return self.scheduler is None

    @contextlib.contextmanager
    def connect(self, needed: int | None = None, retries: int = 0):
        """``with workers.connect() as client:`` a Dask client: of a local cluster of ``n``
        single-threaded processes (closed on exit), or of ``scheduler``'s cluster.

        Parameters
        ----------
        needed : int, optional
            The shards there are: a local cluster starts no more processes than that.
        retries : int
            A local cluster's task whose worker dies is run again on another this many times
            (Dask's ``allowed-failures``); 0: it fails at once (a shard: ``--resume`` computes it again).

        Raises
        ------
        ConfigError
            Dask distributed is not installed.
        WorkerError
            The scheduler cannot be reached, or its cluster has no worker within 10 s.
        """
        try:
            import dask  # the optional extra [distributed]: imported when a run asks for workers
            from distributed import Client, LocalCluster  # (the same extra)
        except ImportError:
            raise ConfigError("--workers / --scheduler need Dask distributed: "
                              "pip install 'uhi-sim[distributed]'") from None
        if self.scheduler is not None:
            try:
                client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise WorkerError(f"--scheduler: cannot reach the Dask scheduler at {self.scheduler} ({first})") from None
            with client:
                try:
                    client.wait_for_workers(1, timeout=10)
                except (TimeoutError, OSError):
                    raise WorkerError(f"--scheduler: the Dask cluster at {self.scheduler} has no workers "
                                      "(start some: dask worker ADDRESS --nthreads 1)") from None
                yield client
            return
        # a crashed worker's shard is not retried: it fails at once, and `--resume` computes it again;
        # a spatial tile's task is (retries): its part is written atomically, so a second run counts nothing twice
        with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
            n = self.n if needed is None else max(1, min(self.n, needed))
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL, memory_limit=0)
            with cluster, Client(cluster) as client:
                yield client


def parse_devices(text: str | None) -> tuple[int, ...]:
    """``--gl-devices`` ("0,1,2") as a tuple of EGL device indices; None or "" gives ()."""
    if not text:
        return ()
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise ConfigError(f"--gl-devices: {text!r} is not a comma-separated list of EGL device indices "
                          "(0,1,...)") from None


def shards(plan: Plan, n: int) -> list[list[str]]:
    """Split a plan's configurations into at most ``n`` shards of about equal render work.

    Parameters
    ----------
    plan : Plan
    n : int
        Workers.

    Returns
    -------
    list of list of str
        Configuration names, each shard in the plan's order; no empty shard. Configurations whose
        recipes share a geometry other than the DSM-only one are in the same shard.
    """
    names = list(plan.recipes)
    parent = {name: name for name in names}

    def root(a: str) -> str:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    owner: dict[str, str] = {}
    for name, r in plan.recipes.items():
        for key in r.keys:
            if key == TERRAIN:
                continue
            if key in owner:
                parent[root(name)] = root(owner[key])
            else:
                owner[key] = name
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(root(name), []).append(name)

    def work(key: str) -> float:
        g = plan.geometries[key]
        return plan.renders(g) * (plan.n_static + g.trees.n_faces)

    def cost(group: list[str]) -> float:
        return sum(work(k) for k in {k for name in group for k in plan.recipes[name].keys})

    loads = [[0.0, []] for _ in range(max(1, min(n, len(groups))))]
    for group in sorted(groups.values(), key=cost, reverse=True):  # longest processing time first
        least = min(loads, key=lambda load: load[0])
        least[0] += cost(group)
        least[1].extend(group)
    order = {name: i for i, name in enumerate(names)}
    return [sorted(members, key=order.__getitem__) for _, members in loads if members]


def shard_renders(scene: Scene, plan: Plan, n: int) -> list[tuple[list[str], int]]:
    """:func:`shards` of ``plan`` (of ``scene``) for ``n`` workers, each with the renders its own plan
    makes."""
    by_name = {c.name: c for c in scene.config.configurations}
    return [(part, make_plan(scene, [by_name[name] for name in part], plan.views).n_renders)
            for part in shards(plan, n)]


class _EventProgress:
    """The progress a worker reports: render counts sent to the coordinator as Dask events, at most
    four times a second (tqdm's ``update`` / ``set_description``)."""

    def __init__(self, worker, topic: str) -> None:
        self._worker = worker
        self._topic = topic
        self._pending = 0
        self._sent = time.monotonic()

    def update(self, n: int = 1) -> None:
        self._pending += n
        if time.monotonic() - self._sent >= 0.25:
            self.flush()

    def set_description(self, desc: str) -> None:  # the coordinator's bar has its own
        pass

    def flush(self) -> None:
        if self._pending:
            self._worker.log_event(self._topic, self._pending)
            self._pending = 0
        self._sent = time.monotonic()


def compute_shard(config: RunConfig, names: list[str], hashes: dict[str, str], gl_devices: tuple[int, ...] = (),
                  topic: str = TOPIC, profile: bool = False) -> tuple[Computed, list[str]]:
    """Worker task: prepare the scene, render ``names`` and write their NetCDF files; render counts
    go to the coordinator on the Dask event ``topic``.

    Returns
    -------
    (Computed, list of str)
        What rendering did, and the warnings that arose (shown by the coordinator; the warnings of
        reading the inputs are not repeated: the coordinator showed them).
    """
    import dask  # the optional extra [distributed]: this runs inside a Dask worker
    from distributed import get_worker  # (the same extra)

    worker = get_worker()
    if gl_devices and isinstance(worker.name, int):
        os.environ["UHI_SIM_GL_DEVICE"] = str(gl_devices[worker.name % len(gl_devices)])
    logging.getLogger("uhi_sim").setLevel(logging.ERROR)
    # xarray's NetCDF writes ask dask for its scheduler; inside a worker that would be a client of the
    # cluster (a lock held through the scheduler per write, and a client left to close at shutdown)
    with _GL_LOCK, dask.config.set(scheduler="synchronous"), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("ignore")  # libraries' deprecation notices are not for the people running it
        warnings.simplefilter("always", UhiSimWarning)
        scene = prepare(config)
        views = plan_views(scene)
        changed = [n for n in names if scene.hashes[n] != hashes[n]]
        if changed:
            raise WorkerError(f"configuration(s) {', '.join(changed)}: a worker read other inputs than the run "
                              "did (files changed during the run, other files at the same paths, or another "
                              f"uhi-sim version: the worker's is {__version__})")
        todo = [c for c in config.configurations if c.name in set(names)]
        progress = _EventProgress(worker, topic)
        done = compute(scene, make_plan(scene, todo, views), progress, profile=profile)
        progress.flush()
        done.phases = {"worker prepare": scene.prepare_s, **done.phases}
        seen = set(run_warnings(scene, views))
    notes = list(dict.fromkeys(str(w.message) for w in caught if str(w.message) not in seen))
    return done, notes


def merge(parts: list[Computed]) -> Computed:
    """One :class:`~uhi_sim.compute.Computed` for several workers' (counts and phase times summed)."""
    out = Computed(workers=len(parts))
    out.renderer = "; ".join(dict.fromkeys(p.renderer for p in parts))
    out.measured = "; ".join(dict.fromkeys(p.measured for p in parts))
    out.passes = PassCounts()
    for p in parts:
        out.renders += p.renders
        out.tiles += p.tiles
        out.names += p.names
        out.heat.update(p.heat)  # per configuration: each is computed by one worker
        for k, v in p.phases.items():
            out.phases[k] = out.phases.get(k, 0.0) + v
        for k, v in vars(p.passes).items():
            setattr(out.passes, k, getattr(out.passes, k) + v)
        for k, v in p.buffers.items():
            out.buffers[k] = out.buffers.get(k, 0) + v if isinstance(v, (int, float)) and not isinstance(v, bool) else v
    return out


def compute_distributed(scene: Scene, plan: Plan, client, workers: Workers, progress: bool = True, echo=print,
                        warn=None, profile: bool = False) -> Computed:
    """Render the configurations of ``plan`` on ``client``'s workers, one shard per worker; see the
    module docstring.

    Parameters
    ----------
    scene : Scene
        The coordinator's (its input hashes are the ones every worker must read).
    plan : Plan
        The :func:`~uhi_sim.plan.make_plan` of the configurations to compute.
    client : distributed.Client
        From :meth:`Workers.connect`.
    workers : Workers
    progress : bool
        One bar over every worker's renders, on stderr.
    echo, warn : callable
        Receive the line naming the shards, and each warning a worker reports (once).

    Returns
    -------
    Computed
        Summed over the workers.

    Raises
    ------
    WorkerError
        A worker failed (its message) or died; raised once every other shard has finished.
    """
    import distributed  # the optional extra [distributed]: the caller has a client of it

    config = scene.config
    todo = list(plan.recipes)
    addresses = sorted(client.nthreads())
    parts, renders = zip(*shard_renders(scene, plan, len(addresses)))
    where = (f"{len(addresses)} local worker processes" if workers.local
             else f"{len(addresses)} workers of {workers.scheduler}")
    echo(f"distributing {len(todo)} configuration(s) over {where}: "
         + "; ".join(f"[{', '.join(p)}]" for p in parts))
    bar = tqdm(total=sum(renders), unit="render", disable=not progress, dynamic_ncols=True, desc="uhi-sim",
               mininterval=0.1 if sys.stderr.isatty() else 5.0)
    run_id = f"{os.getpid()}-{time.time_ns()}"  # another run on the same cluster has its own
    topic = f"{TOPIC}-{run_id}"
    client.subscribe_topic(topic, lambda event: bar.update(event[1]))
    devices = tuple(workers.gl_devices) if workers.local else ()
    futures = {}
    for i, part in enumerate(parts):
        pin = {"workers": [addresses[i]], "allow_other_workers": False} if workers.local else {}
        fut = client.submit(compute_shard, config, part, {n: scene.hashes[n] for n in part}, devices, topic, profile,
                            key=f"uhi-sim-shard-{i}-{run_id}", pure=False, **pin)
        futures[fut] = part
    done, failed, shown = [], [], set()
    try:
        for fut in distributed.as_completed(list(futures)):
            part = futures[fut]
            try:
                result, notes = fut.result()
            except UhiSimError as exc:
                failed.append(f"{', '.join(part)}: {exc}")
                continue
            except distributed.KilledWorker:
                failed.append(f"{', '.join(part)}: the worker process died (crashed or was killed)")
                continue
            except Exception as exc:  # noqa: BLE001 - reported as one line; the other shards go on
                failed.append(f"{', '.join(part)}: {type(exc).__name__}: {exc}")
                continue
            done.append(result)
            for note in notes:
                if note not in shown:
                    shown.add(note)
                    (warn or echo)(note)
        if not failed:  # every render is done; the last counts may still be on their way
            bar.n = bar.total
            bar.refresh()
    finally:
        with contextlib.suppress(Exception):
            client.unsubscribe_topic(topic)
        bar.close()
    if failed:
        kept = [n for r in done for n in r.names]
        raise WorkerError(f"{len(failed)} of {len(parts)} shard(s) failed ({'; '.join(failed)}); "
                          f"{len(kept)} configuration(s) finished and kept"
                          + (f" ({', '.join(kept)})" if kept else "")
                          + ", `uhi-sim run CONFIG --resume` computes the rest")
    return merge(done)


def tile_task(city, tile, names: list[str], gl_devices: tuple[int, ...] = ()):
    """Worker task of a tiled run (:func:`uhi_sim.tiles.compute_tile`): one tile, some configurations,
    its parts written atomically; the worker's GL context is kept for its next tiles."""
    import dask  # the optional extra [distributed]: this runs inside a Dask worker
    from distributed import get_worker  # (the same extra)

    worker = get_worker()
    if gl_devices and isinstance(worker.name, int):
        os.environ["UHI_SIM_GL_DEVICE"] = str(gl_devices[worker.name % len(gl_devices)])
    logging.getLogger("uhi_sim").setLevel(logging.ERROR)
    with _GL_LOCK, dask.config.set(scheduler="synchronous"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return compute_tile(city, tile, names)


def compute_tiles_distributed(city, tasks: list, client, workers: Workers, progress: bool = True,
                              echo=print) -> list:
    """Run a tiled run's tasks ((tile, names) pairs) on ``client``'s workers; each writes its parts.

    The city (site, sun, trees, the height summary) goes to every worker once (``scatter``); a task
    whose worker dies is run again elsewhere (:meth:`Workers.connect` ``retries``). Returns the
    :class:`~uhi_sim.tiles.TileDone` of every task.

    Raises
    ------
    WorkerError
        A task failed (its message) or its workers died too often; raised once the others finished
        (their parts are kept: ``--resume`` skips them).
    """
    import distributed  # the optional extra [distributed]: the caller has a client of it

    n = len(client.nthreads())
    where = f"{n} local worker processes" if workers.local else f"{n} workers of {workers.scheduler}"
    echo(f"distributing {len(tasks)} tile task(s) over {where}")
    shared = client.scatter(city, broadcast=True)
    devices = tuple(workers.gl_devices) if workers.local else ()
    run_id = f"{os.getpid()}-{time.time_ns()}"
    futures = {client.submit(tile_task, shared, tile, names, devices, key=f"uhi-sim-tile-{tile.name}-{i}-{run_id}",
                             pure=False): (tile, names) for i, (tile, names) in enumerate(tasks)}
    bar = tqdm(total=len(tasks), unit="task", disable=not progress, dynamic_ncols=True, desc="uhi-sim tiles",
               mininterval=0.1 if sys.stderr.isatty() else 5.0)
    done, failed = [], []
    try:
        for fut in distributed.as_completed(list(futures)):
            tile, names = futures[fut]
            try:
                done.append(fut.result())
            except distributed.KilledWorker:
                failed.append(f"{tile.name} ({', '.join(names)}): its workers died (crashed or were killed)")
            except Exception as exc:  # noqa: BLE001 - reported as one line; the other tasks go on
                failed.append(f"{tile.name} ({', '.join(names)}): {type(exc).__name__}: {exc}")
            bar.update(1)
    finally:
        bar.close()
    if failed:
        raise WorkerError(f"{len(failed)} of {len(tasks)} tile task(s) failed ({'; '.join(failed[:3])}"
                          + ("; ..." if len(failed) > 3 else "") + "); the finished tiles are kept, "
                          "`uhi-sim run CONFIG --resume` computes the rest")
    return done
