"""Where bytes come from and go to: ``urls`` (fsspec locations, fetch with sha256 check),
``store`` (a build's output folder, local or at a URL, with the one atomic-write helper),
``inputs`` (drives read from a URL into a local cache), ``lock`` (one build per OUT)."""
