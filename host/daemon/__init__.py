"""The print-station daemon: printers from a TOML config, a persistent job queue per printer,
and an HTTP API (its own under /api/v1/, and the OctoPrint subset slicers upload to).

    settings.py   the daemon's TOML config and its state directory
    store.py      the SQLite job record
    worker.py     one thread per printer: connect, slice, stream, reconnect
    slice_job.py  slicing an STL job in a child process
    station.py    the printers and the store together: what the HTTP layer calls
    events.py     progress and temperature fan-out to server-sent-event clients
    auth.py       the API key
    errors.py     what the station refuses, each with its HTTP status
    uploads.py    safe names and streamed writes for uploaded files
    app.py        the FastAPI app factory and its JSON error handling
    api_v1.py     adahost's own REST API
    octoprint.py  the OctoPrint compatibility layer
    server.py     running it all under uvicorn
"""
