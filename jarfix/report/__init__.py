"""The quality report: motion statistics (statistics), the report built file by file (builder), two
files compared (compare), the HTML page (html) and its plots (plots)."""
