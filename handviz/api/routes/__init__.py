"""The service's routes, one ``APIRouter`` per module; ``create_app`` includes each."""
