from camnet.cli import main

raise SystemExit(main())
