"""The command-line tools (``python -m core.tools.<name>``): training, export of the default
checkpoint, the data cache, evaluation, benchmarks and checks. None of them ships in the add-on."""
