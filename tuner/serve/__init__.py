"""`tune serve`: the `tune` commands as jobs of an HTTP service, with a job store, live progress, artifacts and a web page.

- :mod:`tuner.serve.store`: the job table (SQLite, WAL), the service's only durable state;
- :mod:`tuner.serve.commands`: what a job may ask of each command, checked by the CLI's own parser and readers;
- :mod:`tuner.serve.worker`: a job as a dask task running the real command line;
- :mod:`tuner.serve.runner`: the server's side of the tasks: submit, follow, file the results;
- :mod:`tuner.serve.app`: the FastAPI app (the API under ``/api``, the page in ``web/``);
- :mod:`tuner.serve.client`: `tune submit`, a command line sent to a running service.

The service imports the library; the library never imports the service.
"""
