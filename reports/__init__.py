"""perchbench reports: the Markdown summary, tables and figures built from a results folder."""
