"""What the rendered book needs beyond the library: tables as HTML, the reproduction report."""
