"""Where the service keeps things: the metadata schema and its migrations (db, migrations/), every
query (repository), clip and result bytes (blobs), and the Store that holds both (store)."""
