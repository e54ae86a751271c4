"""Automated organelle biopsy: the injector, the workflow, campaigns (ch. 9)."""
