"""The build's stages, in the order data flows through them.

``plan`` (with ``windows`` and ``split``): a parsed drive + config -> windows per TTE, no pixels.
``roi``, ``flow``, ``extract``: one sequential decode -> crops and flow fields per window;
``mark``: the target's box drawn into a window's frames (``--mark-target``).
``units``: the work unit (drive, frame chunk): cut, run (extract + encode + blob), resume.
``blobs``: a unit's encoded samples on disk; ``pack``: blobs -> deterministic shards.
"""
