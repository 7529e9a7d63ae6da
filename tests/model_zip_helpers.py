"""Model zips as earlier versions saved them: a copy with some saved attributes removed or changed."""

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def saved_before(zip_in: Path, zip_out: Path, without: tuple[str, ...], changed: Mapping[str, Any] | None = None) -> None:
    """
    Copy a model zip without the saved attributes ``without`` (as a zip saved before they existed), with ``changed``
    set in its ``data`` member.
    """
    with zipfile.ZipFile(zip_in) as source, zipfile.ZipFile(zip_out, "w") as target:
        for item in source.infolist():
            payload = source.read(item.filename)
            if item.filename == "data":
                data = json.loads(payload)
                for key in without:
                    del data[key]
                data.update(changed or {})
                payload = json.dumps(data).encode()
            target.writestr(item, payload)
