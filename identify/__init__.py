"""robocal.identify (under construction)."""
