"""A Zenoh router in Python: one ``mode: router`` session that runs until SIGTERM/SIGINT.

    python -m gateway.router --zenoh-config deploy/zenoh/rig/router.json5 [--listen ENDPOINT]

The rig's router is where authentication (TLS/mTLS, usrpwd) and access control are enforced;
its config file says how (``deploy/zenoh/templates/router.json5.in``). This module only opens
the session, reports readiness (log line and, under systemd ``Type=notify``, ``READY=1`` plus
watchdog pings), waits for a stop signal and closes the session. ``zenohd`` with the same
json5 file is a drop-in alternative. It declares nothing itself: entities of the router's own
session would bypass the access control.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from types import FrameType

import zenoh

from gateway.contract.cli_main import CliParser, prepare_parser, run_main
from gateway.contract.cli_options import add_zenoh_arguments, make_config, resolve_config_file, zenoh_error_text
from gateway.contract.errors import ConfigError

logger = logging.getLogger(__name__)


@dataclass
class RouterOptions:
    """Where the router's config comes from (file first, then command-line endpoints)."""

    zenoh_config: str | None = None
    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    lease_ms: int | None = None


class SystemdNotifier:
    """sd_notify over ``$NOTIFY_SOCKET`` (no-op when not started by systemd ``Type=notify``)."""

    def __init__(self, address: str | None = None) -> None:
        self._address = address if address is not None else os.environ.get("NOTIFY_SOCKET", "")
        if self._address.startswith("@"):  # abstract namespace socket
            self._address = "\0" + self._address[1:]

    @property
    def enabled(self) -> bool:
        return bool(self._address)

    def notify(self, state: str) -> None:
        if not self._address:
            return
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
                sock.sendto(state.encode(), self._address)
        except OSError as e:  # systemd gone or socket unreadable: the router keeps routing
            logger.warning("sd_notify %r to %r failed: %s", state, self._address, e)


def watchdog_interval_s(environ: dict[str, str] | None = None) -> float | None:
    """Half of systemd's ``WATCHDOG_USEC`` in seconds, or None when the watchdog is off."""
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC", "")
    pid = env.get("WATCHDOG_PID", "")
    if not usec.isdigit() or int(usec) <= 0 or (pid and pid != str(os.getpid())):
        return None
    return int(usec) / 2e6


class Router:
    """One router session; :meth:`run` blocks until :meth:`stop` (or a signal) is called."""

    #: Period of the "still routing" debug log and the watchdog fallback, s.
    HEARTBEAT_S = 5.0
    #: Longest wait for the session to close on stop, s (systemd's TimeoutStopSec is 10 s).
    CLOSE_TIMEOUT_S = 5.0

    def __init__(self, options: RouterOptions, notifier: SystemdNotifier | None = None) -> None:
        self.options = options
        self.notifier = notifier or SystemdNotifier()
        self._stop = threading.Event()

    def config(self) -> zenoh.Config:
        """The router's ``zenoh.Config``; raises :class:`ConfigError` for unusable files."""
        try:
            conf = make_config(
                mode="router",
                listen=self.options.listen,
                connect=self.options.connect,
                config_file=self.options.zenoh_config,
                lease_ms=self.options.lease_ms,
            )
        except zenoh.ZError as e:
            raise ConfigError(f"cannot build the router config from {self.options.zenoh_config!r}: "
                              f"{zenoh_error_text(e)}") from e
        return conf

    def stop(self) -> None:
        self._stop.set()

    def on_signal(self, signum: int, _frame: FrameType | None) -> None:
        logger.info("router got %s, stopping", signal.Signals(signum).name)
        self.stop()

    def run(self) -> bool:
        """Route until stopped; False if the session did not close within :attr:`CLOSE_TIMEOUT_S`."""
        conf = self.config()
        try:
            session = zenoh.open(conf)
        except zenoh.ZError as e:
            raise ConfigError(f"cannot open the router session: {zenoh_error_text(e)}") from e
        try:
            listen = conf.get_json("listen/endpoints")
            logger.info("router %s ready, listening on %s", session.info.zid(), listen)
            self.notifier.notify("READY=1\nSTATUS=routing")
            period_s = watchdog_interval_s() or self.HEARTBEAT_S
            while not self._stop.wait(period_s):
                self.notifier.notify("WATCHDOG=1")
                logger.debug("router routing, %d routers connected", len(list(session.info.routers_zid())))
            self.notifier.notify("STOPPING=1")
        finally:
            closed = self._close(session)
        if closed:
            logger.info("router stopped")
        else:
            logger.error("router session did not close within %.1f s", self.CLOSE_TIMEOUT_S)
        return closed

    def _close(self, session: zenoh.Session) -> bool:
        # Closing is done by zenoh's runtime; bound the wait so a stuck link cannot keep a
        # stopping router (and systemd's stop job) hanging.
        done = threading.Event()

        def close() -> None:
            try:
                session.close()
            finally:
                done.set()

        threading.Thread(target=close, name="router-close", daemon=True).start()
        return done.wait(self.CLOSE_TIMEOUT_S)


def build_parser() -> argparse.ArgumentParser:
    parser = CliParser(prog="python -m gateway.router", description=__doc__.splitlines()[0],
                       epilog="rigbus logs at INFO by default (--log-level); zenoh's own (Rust) log follows "
                              "RUST_LOG, e.g. RUST_LOG=zenoh::net::routing::interceptor=debug")
    add_zenoh_arguments(parser)
    return prepare_parser(parser)


def run_router(args: argparse.Namespace) -> int:
    """Route until a signal; 1 if the session did not close in time."""
    # Zenoh's Rust log goes to stderr (the journal under systemd); warnings by default.
    zenoh.try_init_log_from_env()
    if args.mode not in (None, "router"):
        raise ConfigError(f"the router runs in mode router, not {args.mode}")
    if args.multicast_scouting:
        raise ConfigError("the rig router never enables multicast scouting")
    router = Router(RouterOptions(resolve_config_file(args.zenoh_config), args.listen, args.connect, args.lease_ms))
    signal.signal(signal.SIGTERM, router.on_signal)
    signal.signal(signal.SIGINT, router.on_signal)
    if not router.run():
        # The close thread is still inside zenoh: leave without waiting for it at exit.
        logging.shutdown()
        os._exit(1)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(build_parser(), argv, default_log_level="INFO", func=run_router)


if __name__ == "__main__":
    sys.exit(main())
