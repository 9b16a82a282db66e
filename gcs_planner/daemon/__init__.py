"""asyncio edge: links, vehicle registry, orchestration, control API, journal."""
