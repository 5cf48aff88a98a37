import sys

try:
    from runtime_py.cli.main import main
except KeyboardInterrupt:        # Ctrl-C while the command line loads: no traceback
    print("interrupted (Ctrl-C)", file=sys.stderr)
    raise SystemExit(130) from None

raise SystemExit(main())
