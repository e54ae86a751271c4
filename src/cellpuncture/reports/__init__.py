"""Reports: book-versus-ours tables and plots."""
