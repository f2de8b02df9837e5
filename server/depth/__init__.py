"""Monocular metric depth: the estimators, our own DepthNet, its metrics and training."""
