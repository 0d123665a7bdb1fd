from seaeye_calib.cli import main

raise SystemExit(main())
