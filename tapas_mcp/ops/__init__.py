"""Plain functions behind every MCP tool (testable without MCP)."""
