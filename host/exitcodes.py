"""Process exit codes of the `adahost` command, one meaning each (scripts rely on them)."""

OK = 0
BAD_INPUT = 1  # broken STL, wrong option or config, part does not fit
USAGE = 2  # click/typer's own code for a malformed command line
CANCELLED = 3  # the user stopped the job (Ctrl-C); the printer was made safe
PRINTER_ERROR = 4  # the firmware reported a fatal error or reset mid-job
CONNECTION_LOST = 5  # the port disappeared or the printer stopped answering
IO_ERROR = 6  # a file could not be read or written (disk full, permissions)
INTERNAL = 70  # a bug in adahost (EX_SOFTWARE)
