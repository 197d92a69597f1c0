"""Robot and object models: the Panda, the built-in object library, object folders."""
