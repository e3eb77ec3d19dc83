"""openvln-dashboard: the live view of an openvln stack in a browser.

It connects to a Zenoh router as a client, only subscribes and queries (remote monitoring is
read-only), and serves the viser page on --host:--port (127.0.0.1 unless told otherwise: use
--host 0.0.0.0 only on a trusted network, or an ssh tunnel: ssh -L 8080:127.0.0.1:8080 HOST).
"""

import argparse
import signal
import sys
import threading

import viser
import zenoh

from . import __version__
from .app import run
from .bus import BusState, log, session_config


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="openvln-dashboard", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="Zenoh router to connect to (repeatable; default tcp/127.0.0.1:7447)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the web page binds (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8080, help="web page port (default 8080)")
    parser.add_argument("--hz", type=float, default=20.0,
                        help="most drawing rounds per second (default 20)")
    parser.add_argument("--hide", default="",
                        help="comma-separated kinds of scene primitives hidden at start "
                             "(ground, road, building, park, square, water, object); "
                             "each has a checkbox in the page")
    parser.add_argument("--exit-on-stdin-eof", action="store_true",
                        help="stop when stdin closes (how `openvln up` ends the dashboard it "
                             "started, however it ends itself)")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    args = parser.parse_args(argv)
    if not 0 < args.port < 65536:
        parser.error(f"--port {args.port}: not a TCP port")
    if not 0 < args.hz <= 120:
        parser.error(f"--hz {args.hz}: must be in (0, 120]")
    connect = args.connect or ["tcp/127.0.0.1:7447"]

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if args.exit_on_stdin_eof:
        def watch_stdin():
            while sys.stdin.buffer.read(4096):
                pass
            stop.set()

        threading.Thread(target=watch_stdin, name="stdin", daemon=True).start()
    zenoh.init_log_from_env_or("error")
    try:
        session = zenoh.open(session_config(connect))
    except zenoh.ZError as e:
        raise SystemExit(f"openvln-dashboard: cannot reach the router at {connect}: {e}")
    state = BusState(session)
    server = viser.ViserServer(host=args.host, port=args.port, label="openvln", verbose=False)
    log(f"serving http://{args.host}:{args.port} (router {', '.join(connect)})")
    try:
        run(server, state, [k for k in args.hide.split(",") if k], stop, hz=args.hz)
    finally:
        server.stop()
        state.close()
        session.close()
        log("stopped")


if __name__ == "__main__":
    main()
