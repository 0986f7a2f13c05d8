"""The train_r stage (paper sections 4 and 6.1; DESIGN.md sections 4-5): the R-networks trained
on the groundtruth's train split and compared on its test split (Fig. 7).

What it publishes for later stages: each task folder holds ``WEIGHTS`` (load it with
``pipeline.networks.io.load_weights``) and ``METRICS``; ``examples`` turns a groundtruth crop into
the network's normalized inputs, the same way at training and at use.
"""

from pipeline.train_r.stage import METRICS, WEIGHTS

__all__ = ["METRICS", "WEIGHTS"]
