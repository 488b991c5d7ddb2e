"""File formats, one module each with a ``read``/``write`` pair (installed as ``jarfix.adapters``)."""
