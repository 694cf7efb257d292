"""`shapeverse view`: play a rollout's stage in a browser (docs/VIEWER.md).

    shapeverse view RUN_OR_STAGE [--port 8080] [--host 127.0.0.1]
    shapeverse view RUN_OR_STAGE --export walk.html [--fps 30] [--no-ghosts]
"""

from __future__ import annotations


def _view(args) -> int:
    import time

    from shapeverse_warp.io.usd_read import find_stage
    from shapeverse_warp.outputs import check_outputs
    from shapeverse_warp.viewer.app import export_html, serve
    from shapeverse_warp.viewer.data import load_stage

    stage = find_stage(args.path)
    if args.export:
        check_outputs({"--export": args.export}, inputs={"stage": stage})
    data = load_stage(stage)
    if args.export:
        print(export_html(data, args.export, fps=args.fps, ghosts=not args.no_ghosts))
        return 0
    server, viewer = serve(data, host=args.host, port=args.port, gait=not args.no_gait)
    if args.no_ghosts:
        viewer.ghost_box.value = False
        viewer.scene.set_ghosts_visible(False)
    print(f"viewing {stage}: http://{args.host}:{server.get_port()} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
        server.stop()
    return 0


def register(subparsers) -> None:
    """Add the ``view`` command."""
    view = subparsers.add_parser(
        "view", help="play a rollout in the browser (viser): bodies, ghosts, timeline, gait curves; "
        "--export writes one HTML file"
    )
    view.add_argument("path", metavar="RUN_OR_STAGE", help="a .usdc/.usda/.usd stage or a run directory")
    view.add_argument("--host", default="127.0.0.1", help="address to serve on (0.0.0.0: every interface)")
    view.add_argument("--port", type=int, default=8080, help="port (the next free one if taken)")
    view.add_argument("--export", metavar="FILE.html",
                      help="write a self-contained HTML player instead of serving, then exit")
    view.add_argument("--fps", type=float, default=30.0, help="samples per second of an --export")
    view.add_argument("--no-ghosts", action="store_true", help="without the reference ghosts")
    view.add_argument("--no-gait", action="store_true", help="without the gait curves (faster start)")
    view.set_defaults(func=_view)
