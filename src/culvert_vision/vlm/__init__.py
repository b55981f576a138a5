"""The language in the loop: prompts, schemas, backends and the parsing and repair of answers."""
