# Persistent data: demos (ingest), task models (learner), MCAP recordings (recorder).
# ReadWriteOnce: each claim is written by one single-replica Deployment (strategy Recreate).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: demos
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil}
spec:
  accessModes: [ReadWriteOnce]
  resources: {requests: {storage: 20Gi}}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: models
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil}
spec:
  accessModes: [ReadWriteOnce]
  resources: {requests: {storage: 5Gi}}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mcap
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil}
spec:
  accessModes: [ReadWriteOnce]
  resources: {requests: {storage: 50Gi}}
