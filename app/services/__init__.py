"""Services used by routes, commands and tests alike: procedures, users and logins, identity state, the record, uploads, audit."""
