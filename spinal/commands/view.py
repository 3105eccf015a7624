"""``spinal view RECORDING.rrd [--port P] [--proxy-port G] [--native]``: open a recording in a browser or the
native viewer."""

from __future__ import annotations

from spinal.ports import check_port
from spinal.view import check_recording, native_viewer, start_web_viewer


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "view", help="open a recording in the rerun web viewer (served on 127.0.0.1) or the native viewer",
        description="Serve the rerun web viewer for a recording on 127.0.0.1 only and print the URL to open "
                    "(on a headless server, forward the port with ssh -L first; see README). With --native, "
                    "start the native rerun viewer instead (needs a display). Stop with Ctrl+C.")
    parser.add_argument("recording", metavar="RECORDING.rrd", help="recording written by spinal run, study or a stage")
    parser.add_argument("--port", type=int, default=0,
                        help="TCP port of the web page on 127.0.0.1, 1024-65535 (default 0: any free port)")
    parser.add_argument("--proxy-port", dest="proxy_port", type=int, default=0,
                        help="TCP port on 127.0.0.1 of the proxy the page loads the recording from, 1024-65535 "
                             "(default 0: any free port; fix it to forward both ports over ssh)")
    parser.add_argument("--native", action="store_true",
                        help="start the native viewer instead of serving the web viewer (default: web viewer)")
    parser.set_defaults(func=run)


def run(args) -> int:
    recording = check_recording(args.recording, whole=False)         # the cheap checks first
    ports = None if args.native else (check_port(args.port), check_port(args.proxy_port, "--proxy-port"))
    check_recording(recording)
    if args.native:
        return native_viewer(recording)
    viewer = start_web_viewer(recording, *ports)
    print(f"spinal view: serving {recording} at {viewer.url} (127.0.0.1 only; Ctrl+C to stop)", flush=True)
    try:
        return viewer.process.wait()
    except KeyboardInterrupt:
        print("spinal view: stopped", flush=True)
        return 0
    finally:
        viewer.stop()
