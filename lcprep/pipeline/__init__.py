"""The build's stages, in the order data flows through them.

``plan`` (with ``windows`` and ``split``): a parsed drive + config -> windows per TTE, no pixels.
``roi``, ``flow``, ``extract``: one sequential decode -> crops and flow fields per window;
``mark``: the target's box drawn into a window's frames (``--mark-target``).
``units``: the work unit (drive, frame chunk): cut, run (extract + encode + blob), resume.
``blobs``: a unit's encoded samples on disk; ``pack``: blobs -> deterministic shards.
``sweep``: what an online predictor sees of a drive (``lctrain predict``): every window, cut and
extracted as a build of the same config does.

The face holds what readers outside the build use (lctrain's predict): the sweep, the extractor's
types and the flow parameters' parser.
"""

from lcprep.pipeline.extract import Extracted, ExtractStats, Failed
from lcprep.pipeline.flow import parse_flow_params
from lcprep.pipeline.plan import sweep_drive
from lcprep.pipeline.sweep import extract_windows
from lcprep.pipeline.windows import Window

__all__ = ["ExtractStats", "Extracted", "Failed", "Window", "extract_windows", "parse_flow_params", "sweep_drive"]
