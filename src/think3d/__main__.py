"""``python -m think3d`` runs the command line."""

from think3d.cli import main

main()
