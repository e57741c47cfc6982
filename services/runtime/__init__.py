"""Runtime shared by all services: the bus (local or Zenoh) and the dispatch of validated messages."""
