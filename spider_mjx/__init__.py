"""spider_mjx: simulated eight-legged spiders that learn to walk by population-parallel simulated annealing."""

__version__ = "0.1.0"
