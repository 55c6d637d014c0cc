apiVersion: apps/v1
kind: Deployment
metadata:
  name: ingest
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
    spec:
      containers:
        - name: ingest
          image: bikvil/ingest:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["python", "-m", "bikvil_ingest"]
          env:
            - {name: BIKVIL_SERVICE, value: ingest}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tcp/bikvil-router.bikvil.svc.cluster.local:7447"}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
            - {name: BIKVIL_INGEST_PORT, value: "8080"}
          ports:
            - {name: http, containerPort: 8080, protocol: TCP}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: data, mountPath: /data}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: demos}
---
apiVersion: v1
kind: Service
metadata:
  name: ingest
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
spec:
  type: NodePort
  selector: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
  ports:
    - {name: http, port: 8080, targetPort: 8080, nodePort: 30080, protocol: TCP}
