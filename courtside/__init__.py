"""The `courtside` command line: the batch face of the product."""
