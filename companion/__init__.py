"""The angleshift companion: the service around the guidance core, and its command line."""
