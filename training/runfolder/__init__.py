"""training/runfolder."""
