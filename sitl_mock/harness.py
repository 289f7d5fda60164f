"""Run a mock ``World`` on its own event loop in a background thread (tests, benchmarks, tools).

>>> # with BackgroundWorld(WorldConfig(boats=[...])) as bw:
>>> #     port = bw.autopilot_port("b1"); state = bw.call(lambda w: w.autopilots["b1"].state)

``call(fn)`` runs ``fn(world)`` on the world's loop and returns its result,
so reads of the TRUE state never race the physics.
"""

from __future__ import annotations

import asyncio
import threading

from .world import World, WorldConfig

__all__ = ["BackgroundWorld"]


class BackgroundWorld:
    """Context manager: start the world in a thread on enter, stop it and join on exit."""

    def __init__(self, config: WorldConfig, *, clock=None, log=None, start_timeout_s: float = 10.0):
        self.world = World(config, clock=clock, log=log)
        self._timeout = start_timeout_s
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="sitl_mock-world", daemon=True)

    def _main(self) -> None:
        async def body():
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            try:
                await self.world.start()
            except BaseException as exc:      # report to the starting thread
                self._error = exc
                self._ready.set()
                return
            self._ready.set()
            try:
                await self.world.run(self._stop)
            except BaseException as exc:      # keep it for call()/stop() to re-raise
                self._error = exc
                raise
        try:
            asyncio.run(body())
        except BaseException as exc:
            self._error = exc
            self._ready.set()

    def start(self) -> "BackgroundWorld":
        self._thread.start()
        if not self._ready.wait(self._timeout):
            raise TimeoutError("mock world did not start in time")
        if self._error is not None:
            self._thread.join(self._timeout)
            raise self._error
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(self._timeout)
        if self._thread.is_alive():
            raise TimeoutError("mock world did not stop in time")
        if self._error is not None:
            raise RuntimeError("the mock world crashed") from self._error

    def __enter__(self) -> "BackgroundWorld":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def call(self, fn, timeout_s: float = 10.0):
        """Run ``fn(world)`` on the world's loop; return its result."""
        async def run():
            return fn(self.world)
        if self._error is not None:
            raise RuntimeError("the mock world crashed") from self._error
        fut = asyncio.run_coroutine_threadsafe(run(), self._loop)
        try:
            return fut.result(timeout_s)
        except BaseException:
            if self._error is not None:
                raise RuntimeError("the mock world crashed") from self._error
            raise

    def autopilot_port(self, boat_id: str) -> int:
        return self.call(lambda w: w.autopilot_port(boat_id))

    def team_port(self, boat_id: str) -> int:
        return self.call(lambda w: w.team_port(boat_id))

    def gcs_ports(self, boat_id: str) -> list[int]:
        """The boat's ground-station TCP ports (``WorldConfig.gcs_tcp_base``)."""
        return self.call(lambda w: w.gcs_ports(boat_id))

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()
