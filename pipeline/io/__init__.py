"""All dataset file I/O: paired ``write_*`` / ``read_*`` functions, one module per record family."""
