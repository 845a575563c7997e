"""rigbus controller: extremum-seeking drilling optimisation (Nystad 2021), pure algorithms plus a thin Zenoh loop."""

__version__ = "0.1.0"
