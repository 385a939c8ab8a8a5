"""`ukgen sweep`: Monte-Carlo campaigns over a spec's random uncertainty set, batched (NumPy, or the C chunk kernel) and chunked over local or Dask engines; the entry point is `run.sweep`."""
