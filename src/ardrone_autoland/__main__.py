"""`python -m ardrone_autoland` runs the CLI."""

from ardrone_autoland.cli import main

main()
