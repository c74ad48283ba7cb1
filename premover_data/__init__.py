"""premover-data: the data pipeline and heads of Premover on a frozen pi0.5 backbone."""

__version__ = "0.1.0"
