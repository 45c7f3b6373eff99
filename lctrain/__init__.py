"""lctrain: stream lcprep shards into the paper's two-stream and spatiotemporal multiplier models.

Imports lcprep's sample decoding (``lcprep.format.sample``) and error classes, nothing else of lcprep.
"""

CLASSES = ("NLC", "LLC", "RLC")
# The model kinds (lctrain.bundle builds them); here so the CLI names them without importing torch.
MODELS = ("disjoint", "multiplier", "spatial", "temporal", "trajectory")
