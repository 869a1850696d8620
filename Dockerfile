FROM python:3.11-slim
WORKDIR /app
# torch: install the CPU build (or a CUDA build on GPU hosts) before the project, from a wheel in
# docker/wheels/ or an index given as --build-arg TORCH_INDEX_URL=...
ARG TORCH_INDEX_URL=""
COPY docker/wheels/ /wheels/
RUN pip install --no-cache-dir --find-links /wheels ${TORCH_INDEX_URL:+--index-url $TORCH_INDEX_URL} "torch==2.13.0"
COPY pyproject.toml README.md alembic.ini ./
COPY app ./app
COPY migrations ./migrations
RUN pip install --no-cache-dir --find-links /wheels -e .
ENV LESIONMAP_DATA_DIR=/data
VOLUME /data
EXPOSE 8000
CMD ["lesionmap", "serve", "--no-worker", "--host", "0.0.0.0"]
