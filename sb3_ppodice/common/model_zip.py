"""
Check a saved SB3 model zip member by member, so that a damaged file is named instead of surfacing as a bare
``json``, ``zipfile`` or ``torch.load`` error.

The check reads every member the way SB3's :func:`~stable_baselines3.common.save_util.load_from_zip_file` does
(``data`` as JSON, each ``.pth`` with ``torch.load(..., weights_only=True)``) and stops at the first that fails.
It never loads with ``weights_only=False``.
"""

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import torch as th

# Members PPODICE adds to PPO's zip
PPODICE_MEMBERS = ("discriminator.pth", "disc_optimizer.pth")


class DamagedModelError(ValueError):
    """A model zip, or one of its members, cannot be read; the message names the file and the member."""


@dataclass(frozen=True)
class ModelZip:
    """What a readable model zip holds."""

    path: Path
    members: tuple[str, ...]

    @property
    def saved_by_ppodice(self) -> bool:
        """Whether the zip holds a discriminator (only PPODICE saves one)."""
        return all(name in self.members for name in PPODICE_MEMBERS)


def saved_file(path: str | Path) -> Path | None:
    """
    :param path: A model path as SB3's ``load`` takes it (with or without ``.zip``)
    :return: The file SB3 would open, or None when there is none (SB3 then raises its own ``FileNotFoundError``)
    """
    path = Path(path)
    for candidate in (path, Path(f"{path}.zip")):
        if candidate.is_file():
            return candidate
    return None


def check_model_zip(path: str | Path) -> ModelZip:
    """
    Read every member of a model zip and name the first damaged one.

    :param path: The model zip
    :return: The zip's member names
    :raises DamagedModelError: When the file is not a zip, a member fails its CRC, ``data`` is not JSON, or a
        ``.pth`` member does not load as tensors
    """
    path = Path(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise DamagedModelError(f"{str(path)!r} is not a readable model zip ({exc})") from None
    with archive:
        names = tuple(archive.namelist())
        if "data" not in names:
            raise DamagedModelError(
                f"{str(path)!r} has no 'data' member: it is cut short, damaged, or not a model saved by stable-baselines3"
            )
        for name in names:
            try:
                content = archive.read(name)
            except Exception as exc:  # CRC (BadZipFile), a broken deflate stream (zlib.error), encryption, EOF, ...
                raise DamagedModelError(f"member {name!r} of {str(path)!r} is damaged ({type(exc).__name__}: {exc})") from None
            if name == "data":
                try:
                    json.loads(content.decode())
                except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                    raise DamagedModelError(
                        f"member 'data' of {str(path)!r} is damaged: it is not valid JSON ({exc})"
                    ) from None
            elif name.endswith(".pth"):
                try:
                    th.load(io.BytesIO(content), map_location="cpu", weights_only=True)
                except Exception as exc:  # torch raises several types (UnpicklingError, RuntimeError, EOFError, ...)
                    # torch's own message advises weights_only=False for a file it cannot read safely: not repeated
                    raise DamagedModelError(
                        f"member {name!r} of {str(path)!r} is damaged: it does not load as saved tensors "
                        f"({type(exc).__name__}); re-save the model or train it again"
                    ) from None
    return ModelZip(path=path, members=names)
