"""Engines that run the per-recording estimates elsewhere than this process's worker pool."""
