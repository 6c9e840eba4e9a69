"""lingonav: language-guided embodied navigation.

Procedural houses and cities, batched simulators, the standard tasks and metrics, baselines,
and loaders for the real datasets.
"""

__version__ = "0.1.0"
