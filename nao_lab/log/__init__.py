"""MCAP trial logs: the topics and their schemas, the recorder and its writer process, the reader."""
