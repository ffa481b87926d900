"""Our plant as an FMI 2.0 co-simulation FMU (PythonFMU builds it, FMPy loads and validates it)."""
