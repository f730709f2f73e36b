"""Support code every layer may use: atomic files, one-line errors, figure layout, the project root."""
