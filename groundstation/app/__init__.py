"""The application: station process, backend, station config, CLI and its commands; the one place where parts are composed."""
