"""Reading model files with errors a user can act on, and without running code from them.

A pickle can name any Python callable, and unpickling calls it: a crafted checkpoint or
vertex-id file would run its code as the user. So PyTorch files load with
``weights_only=True`` (tensors, numbers, strings and plain containers only) and the ``.pkl``
files a user brings go through :class:`RestrictedUnpickler` (numpy arrays, scipy sparse
matrices and plain containers only). SECURITY.md says what is and is not safe to load.
"""

from __future__ import annotations

import io
import pickle
import pickletools
import zipfile
from pathlib import Path

import numpy as np
import torch

from flexgrasp.errors import ModelFileError

#: the globals a ``.pkl`` model file may name: how numpy and scipy.sparse pickle their arrays
SAFE_PICKLE_GLOBALS = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("scipy.sparse._csc", "csc_matrix"),
    ("scipy.sparse._csr", "csr_matrix"),
    ("scipy.sparse.csc", "csc_matrix"),
    ("scipy.sparse.csr", "csr_matrix"),
    ("collections", "OrderedDict"),
    ("_codecs", "encode"),  # how protocol 2 stores bytes under Python 3 (str -> bytes only)
    ("copy_reg", "_reconstructor"),
    ("copyreg", "_reconstructor"),
    ("__builtin__", "object"),
    ("builtins", "object"),
}


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickles only :data:`SAFE_PICKLE_GLOBALS`; any other global is refused before it is
    imported or called."""

    def find_class(self, module: str, name: str):
        if (module, name) in SAFE_PICKLE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(
            f"refused to load '{module}.{name}': only numpy / scipy.sparse arrays and plain "
            "containers are loaded from .pkl files (a pickle can run code; SECURITY.md)"
        )


def pickle_globals(data: bytes) -> set[tuple[str, str]]:
    """The (module, name) globals a pickle would import, read from its opcodes without
    running any of it (``GLOBAL``, and ``STACK_GLOBAL`` with its two strings, memoized or
    not)."""
    found: set[tuple[str, str]] = set()
    strings: list[str | None] = []  # what each push left on the stack, if a string
    memo: dict[int, str | None] = {}
    for op, arg, _ in pickletools.genops(data):
        name = op.name
        if name == "GLOBAL":
            module, _, attr = str(arg).partition(" ")
            found.add((module, attr))
            strings.append(None)
        elif name == "STACK_GLOBAL":
            attr, module = (
                (strings.pop() if strings else None),
                (strings.pop() if strings else None),
            )
            found.add((str(module), str(attr)))
            strings.append(None)
        elif name in (
            "SHORT_BINUNICODE",
            "BINUNICODE",
            "BINUNICODE8",
            "UNICODE",
            "SHORT_BINSTRING",
            "BINSTRING",
            "STRING",
        ):
            strings.append(str(arg))
        elif name in ("MEMOIZE", "PUT", "BINPUT", "LONG_BINPUT"):
            key = len(memo) if name == "MEMOIZE" else int(arg)
            memo[key] = strings[-1] if strings else None
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            strings.append(memo.get(int(arg)))
        else:
            strings.append(None)
    return found


def check_pickle_bytes(data: bytes, where: str, allowed_modules: tuple[str, ...] = ()) -> None:
    """Raise :class:`ModelFileError` if the pickle ``data`` names any global beyond
    :data:`SAFE_PICKLE_GLOBALS` and the modules ``allowed_modules`` (e.g. ``"chumpy."``).
    For files a third-party loader (the smplx package) unpickles itself."""
    try:
        names = pickle_globals(data)
    except Exception as exc:  # noqa: BLE001 - truncated or not a pickle
        raise ModelFileError(f"{where}: not a readable pickle ({exc})") from None
    bad = sorted(
        f"{m}.{n}"
        for m, n in names
        if (m, n) not in SAFE_PICKLE_GLOBALS and not m.startswith(allowed_modules or ("\0",))
    )
    if bad:
        raise ModelFileError(
            f"{where} names Python objects that unpickling would call ({', '.join(bad[:5])}); "
            "flexgrasp loads only numpy / scipy.sparse arrays (and chumpy arrays in MANO / "
            "SMPL-X files) from pickles: a pickle can run code (SECURITY.md)"
        )


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"cannot read {path}: {exc}") from exc


def check_pickle_file(path: str | Path, allowed_modules: tuple[str, ...] = ()) -> None:
    """:func:`check_pickle_bytes` on a file."""
    path = Path(path)
    check_pickle_bytes(_read_bytes(path), str(path), allowed_modules)


def _npy_dtype(f) -> np.dtype:
    """The dtype in the header of the .npy stream ``f`` (left just after the header)."""
    fmt = np.lib.format
    version = fmt.read_magic(f)
    if version == (1, 0):
        return fmt.read_array_header_1_0(f)[2]
    if version == (2, 0):
        return fmt.read_array_header_2_0(f)[2]
    return fmt._read_array_header(f, version)[2]  # 3.0 (utf-8 field names): no public reader


def check_npz_file(path: str | Path) -> None:
    """Raise :class:`ModelFileError` if an object array in the ``.npz`` ``path`` holds a pickle
    naming anything beyond numpy arrays and plain containers (numpy would unpickle it under
    ``allow_pickle=True``); arrays of plain dtypes are fine."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            for member in z.namelist():
                with z.open(member) as f:
                    if _npy_dtype(f).hasobject:
                        check_pickle_bytes(f.read(), f"{path} ({member})")
    except ModelFileError:
        raise
    except Exception as exc:  # noqa: BLE001 - not a zip of .npy files
        raise ModelFileError(f"{path}: not a readable .npz file ({exc})") from None


def load_pickle_file(path: str | Path):
    """A ``.pkl`` file through :class:`RestrictedUnpickler` (latin1, for Python 2 pickles);
    unreadable or refused contents raise :class:`ModelFileError` naming the file."""
    path = Path(path)
    data = _read_bytes(path)
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except Exception as exc:  # noqa: BLE001 - refused globals, truncated or not a pickle
        raise ModelFileError(f"{path}: not a loadable pickle ({exc})") from exc


def load_torch_file(path: str | Path):
    """``torch.load`` on the CPU with ``weights_only=True``; a missing or unreadable file,
    or one holding Python objects beyond weights, raises :class:`ModelFileError`."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "global" not in str(exc).lower():  # corrupt, not a refused object
            raise ModelFileError(f"cannot read {path} as a PyTorch file: {exc}") from None
        blocked = next((ln for ln in str(exc).splitlines() if "global" in ln.lower()), "")
        raise ModelFileError(
            f"{path} holds Python objects beyond weights, which flexgrasp does not load (a "
            "checkpoint's pickle can run code; SECURITY.md). If you trust the file, keep its "
            "weights only: torch.save({'state_dict': torch.load(PATH, weights_only=False)"
            "['state_dict']}, NEW_PATH), and point flexgrasp at NEW_PATH. "
            f"({blocked.strip()[:300]})"
        ) from None
    except Exception as exc:  # corrupt or not a torch file
        raise ModelFileError(f"cannot read {path} as a PyTorch file: {exc}") from exc
