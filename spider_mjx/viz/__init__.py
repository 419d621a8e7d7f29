"""Rerun recordings and plots of runs."""
