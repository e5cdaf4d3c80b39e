"""Learned policies: SB3 policy classes and feature extractors (``networks``), and the shipped
policy format with the predictors that act from it (``predictors``)."""
