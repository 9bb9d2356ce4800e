"""``python -m tapas_mcp`` == ``tapas-mcp``."""

from tapas_mcp.cli import main

if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
