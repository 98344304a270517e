"""Robust tuning: plant uncertainty as data (``[uncertainty]``, ``--vary``), its samples,
and ``psmc-tuner robust`` (a gain set's fraction stable over the samples)."""
