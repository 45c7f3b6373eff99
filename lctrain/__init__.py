"""lctrain: stream lcprep shards into the paper's two-stream and spatiotemporal multiplier models.

``data`` (manifest, stream, transforms) -> ``models`` -> ``fit`` (train, evaluate, checkpoints) ->
``predict`` (whole drives) -> ``anticipation``; ``grid`` runs the paper's tables; ``cli`` the
commands. lcprep is reached only through its faces (docs/design.md, "The lcprep faces lctrain uses").
"""

CLASSES = ("NLC", "LLC", "RLC")
# The model kinds (lctrain.models.bundle builds them); here so the CLI names them without importing torch.
MODELS = ("disjoint", "multiplier", "spatial", "temporal", "trajectory", "framepool", "r2plus1d", "fused")
