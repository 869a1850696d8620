"""Infrastructure: settings, database, security, migrations, templating, shared field types."""
