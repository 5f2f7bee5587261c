"""Files: measurement records (``t,u,y`` CSV and a third-party format), the versioned stage-model
file, and atomic output (a file is complete or absent).
"""
