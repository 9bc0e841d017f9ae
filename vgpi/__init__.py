"""vgpi: the VGPI / GVCCI toolkit for visual grounding in language-guided pick-and-place."""

__version__ = "0.1.0"
