"""Paper results computed from raw records: Table I (``table1``), Fig. 5 (``figure5``), and the
drivers that train or load runs and evaluate them (``experiments``)."""
