"""What the project knows of its own FMUs: the catalogue, the build (with its native loader),
the FMUs' event roles for the master, and the generated variable table."""
