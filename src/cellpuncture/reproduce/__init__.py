"""Reproductions of the book's tables and figures, one module each, ours beside the book's."""
