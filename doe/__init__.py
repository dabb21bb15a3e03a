"""robocal.doe (under construction)."""
