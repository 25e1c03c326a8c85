"""``headadapt batch``: a manifest of demonstration logs and head tracks run as a graph of jobs.

``manifest`` reads and checks the TOML manifest (every refusal names its line and key) before any
job starts; ``jobs`` turns it into jobs (ingest -> index -> adapt -> report), each an argument
list of the single command, with the content key and the done-record that make a rerun skip what
is unchanged; ``worker`` runs one job (the click command, in-process) and writes its log;
``local`` and ``cluster`` run the jobs on a process pool or a Dask cluster; ``run`` drives them.
"""
