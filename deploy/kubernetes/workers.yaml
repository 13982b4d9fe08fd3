# voxevo workers on Kubernetes: a Deployment of `voxevo worker` pods pulling from one server (docs/scale.md).
#
#   kubectl create secret generic voxevo-token --from-literal=token=THE-TOKEN   # the server's token
#   export VOXEVO_IMAGE=registry.example.org/voxevo:0.1.0     # built from deploy/Dockerfile
#   export VOXEVO_SERVER=http://head.example.org:8765         # the server, as the pods reach it
#   export VOXEVO_WORKERS=8 VOXEVO_WORKER_CPUS=4 VOXEVO_WORKER_MEMORY=4Gi VOXEVO_WORKER_BATCH=4
#   envsubst < deploy/kubernetes/workers.yaml | kubectl apply -f -
#
# The variables, all required (tests/deploy/test_deploy.py renders the file with them):
#   VOXEVO_IMAGE          the image
#   VOXEVO_SERVER         the server URL
#   VOXEVO_WORKERS        pods (replicas)
#   VOXEVO_WORKER_CPUS    whole cores per pod: its CPU request and its worker processes, one per core
#   VOXEVO_WORKER_MEMORY  memory per pod (request and limit), e.g. 4Gi
#   VOXEVO_WORKER_BATCH   jobs per claim (the worker's default is 4)
# The token comes from the Secret voxevo-token (key: token), never from this file.
#
# Liveness is the worker's own: each worker process rewrites /tmp/voxevo-health.<pid> every few seconds
# (--health-file, worker/health.py), and `--check-health` fails once one has gone 60 s without, e.g. a
# process the OOM killer took; a worker waiting for an unreachable server stays alive and keeps trying.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: voxevo-worker
  labels:
    app.kubernetes.io/name: voxevo-worker
spec:
  replicas: ${VOXEVO_WORKERS}
  selector:
    matchLabels:
      app.kubernetes.io/name: voxevo-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: voxevo-worker
    spec:
      # SIGTERM first: the worker finishes the batch in hand and releases the rest of its claim
      terminationGracePeriodSeconds: 120
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: worker
          image: ${VOXEVO_IMAGE}
          command: ["voxevo", "worker", "--processes", "${VOXEVO_WORKER_CPUS}", "--batch", "${VOXEVO_WORKER_BATCH}",
                    "--health-file", "/tmp/voxevo-health"]
          env:
            - name: VOXEVO_SERVER
              value: "${VOXEVO_SERVER}"
            - name: VOXEVO_TOKEN
              valueFrom:
                secretKeyRef:
                  name: voxevo-token
                  key: token
          resources:
            requests:
              cpu: "${VOXEVO_WORKER_CPUS}"
              memory: "${VOXEVO_WORKER_MEMORY}"
            limits:
              memory: "${VOXEVO_WORKER_MEMORY}"
          # the first files appear once the processes have imported the engine: up to 5 minutes
          startupProbe:
            exec:
              command: ["voxevo", "worker", "--health-file", "/tmp/voxevo-health", "--check-health"]
            periodSeconds: 10
            timeoutSeconds: 10
            failureThreshold: 30
          livenessProbe:
            exec:
              command: ["voxevo", "worker", "--health-file", "/tmp/voxevo-health", "--check-health"]
            periodSeconds: 30
            timeoutSeconds: 10
            failureThreshold: 3
