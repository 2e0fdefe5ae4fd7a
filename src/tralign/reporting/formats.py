"""The output formats of every table (``--format``), apart from ``tables`` (which needs pandas)
so that ``tralign --help`` does not import pandas."""

FORMATS = ("table", "json", "csv", "markdown")
