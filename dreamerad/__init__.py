"""The ``dreamerad`` command: a thin root over the toolkit's packages (see ``dreamerad.cli``)."""
