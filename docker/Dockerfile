# Images of the two era-teleop programs, built from the repository root:
#
#   docker build -f docker/Dockerfile --target sim     -t era-teleop-sim .
#   docker build -f docker/Dockerfile --target console -t era-teleop-console .
#
# (docker/compose.yaml builds both.) One base stage holds Python and the installed package, and one
# gl stage adds the EGL libraries MuJoCo renders with offscreen, so the two targets share its layers:
# the sim renders its cameras, the console its predicted tool view (the camera at the commanded pose).

FROM python:3.11-slim-bookworm AS base

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The programs run as an unprivileged user; uid 10001 is what mounted secrets must be readable by.
RUN useradd --create-home --uid 10001 --user-group era

COPY . /opt/era
# A plain install: the MJCF model and meshes ship inside the package (era_common/assets, found
# with importlib.resources), so the image holds the installed package and not the source tree.
RUN pip install /opt/era && rm -rf /opt/era


FROM base AS gl
# Off-screen rendering with EGL through Mesa (llvmpipe when there is no GPU): the GLVND EGL loader,
# Mesa's EGL vendor library and its DRI drivers, and libOpenGL, which PyOpenGL loads first on EGL.
# libglib2.0-0 is cheap insurance for OpenCV's JPEG encoder wheels.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
ENV MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl


FROM gl AS sim
USER era
# Zenoh traffic only (no port of its own to publish: it connects out to the router).
ENTRYPOINT ["era-sim"]
CMD ["--help"]


FROM gl AS console
# The 3D scene is drawn by viser in the browser; MuJoCo renders only the predicted tool view here.
USER era
EXPOSE 8080
ENTRYPOINT ["era-console"]
CMD ["--help"]
