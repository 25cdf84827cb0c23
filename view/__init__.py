"""`archipel view`: a web page of a live or recorded run, served by archipel itself."""
