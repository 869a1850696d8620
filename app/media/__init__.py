"""Media for the browser: decoded frames and thumbnails."""
