"""The ``sdtree`` evaluation method (``method``): Mueller et al.'s practical path guiding, trained
within the time budget. The SD-tree guide it trains is ``pipeline.render.guided.sdtree``."""
