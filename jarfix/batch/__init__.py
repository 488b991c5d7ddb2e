"""Running many files: folders and archives, batches and worker processes, resuming, Dask,
the progress bar. The algorithm never imports it."""
