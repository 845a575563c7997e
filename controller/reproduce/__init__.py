"""Offline reproductions of the thesis' published runs (Articles 1-3): one module per article, shared CSV/plots."""
