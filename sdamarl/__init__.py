"""SDA-MARL library: evaluation metrics, networks, diffusion policy, losses, replay, labels, training.

Submodules are imported on demand (``from sdamarl.evaluation import tracking_metrics``).
"""

__version__ = "0.1.0"
