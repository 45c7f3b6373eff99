"""Where bytes come from and go to: ``urls`` (fsspec locations, fetch with sha256 check),
``store`` (a build's output folder, local or at a URL, with the one atomic-write helper),
``inputs`` (drives read from a URL into a local cache), ``lock`` (one build per OUT).

The face holds the one atomic-write helper (``atomic``), which every output goes through, and the
one JSON writer (``jsonio``: ``json_bytes``, ``atomic_write_json``)."""

from lcprep.io.atomic import atomic_path, atomic_write, atomic_write_bytes
from lcprep.io.jsonio import atomic_write_json, json_bytes

__all__ = ["atomic_path", "atomic_write", "atomic_write_bytes", "atomic_write_json", "json_bytes"]
