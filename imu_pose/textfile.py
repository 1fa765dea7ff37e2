"""Open plain, gzip or xz text files alike, chosen by content rather than by name."""

import gzip
import lzma
from collections.abc import Iterator
from pathlib import Path

from imu_pose.errors import MotionFileError

_GZIP_MAGIC = b"\x1f\x8b"
_XZ_MAGIC = b"\xfd7zXZ\x00"


def read_text(path: str | Path, latin1_fallback: bool = False) -> str:
    """The whole decompressed text of ``path``; a one-line :class:`MotionFileError` on failure.

    ``latin1_fallback``: text that is not UTF-8 is read as Latin-1 instead of failing (ASF/AMC
    exporters write Windows paths in the local code page into comment lines, as HDM05's "für").
    """
    path = Path(path)
    try:
        with path.open("rb") as raw:
            head = raw.read(6)
        if head.startswith(_GZIP_MAGIC):
            data = gzip.decompress(path.read_bytes())
        elif head.startswith(_XZ_MAGIC):
            data = lzma.decompress(path.read_bytes())
        else:
            data = path.read_bytes()
    except FileNotFoundError:
        raise MotionFileError(path, "no such file") from None
    except IsADirectoryError:
        raise MotionFileError(path, "is a directory, expected a file") from None
    except (OSError, EOFError, lzma.LZMAError) as error:
        raise MotionFileError(path, f"cannot decompress ({error})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        if latin1_fallback and b"\x00" not in data:
            return data.decode("latin-1")
        raise MotionFileError(path, f"not a text file (byte {error.start} is not UTF-8)") from None


def numbered_lines(text: str) -> Iterator[tuple[int, str]]:
    """(1-based line number, line without its end) for each line of ``text``."""
    return enumerate(text.splitlines(), start=1)
