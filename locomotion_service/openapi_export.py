"""Write the app's OpenAPI document: `python -m locomotion_service.openapi_export openapi/openapi.json`."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .app import create_app
from .config import Settings


def openapi_text() -> str:
    """The OpenAPI document as stable, pretty JSON text (what openapi/openapi.json must hold)."""
    app = create_app(Settings())
    return json.dumps(app.openapi(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0] in ("-h", "--help"):
        print("usage: python -m locomotion_service.openapi_export OUTPUT.json", file=sys.stderr)
        return 2
    target = Path(args[0])
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(openapi_text(), encoding="utf-8")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
