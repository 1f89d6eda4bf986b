"""The solve queue: job rows in the database, run by an embedded process pool or by Dask."""
