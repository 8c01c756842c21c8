"""NAO over NAOqi: the backend, the emulator and its services, the wire codec, the qi SDK.

qi is imported when a backend connects or an emulator starts, never at import.
"""
