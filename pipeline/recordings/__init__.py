"""The stages that make, combine, describe or export recordings without estimating anything:
``simulate``, ``merge``, ``info``, ``export`` and ``demo`` (the whole chain on a bundled sample)."""
